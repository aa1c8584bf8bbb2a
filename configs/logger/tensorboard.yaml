# TensorBoard event files in <run dir>/tensorboard (tensorboard --logdir outputs/)
tensorboard:
  _target_: lightning.pytorch.loggers.TensorBoardLogger
  save_dir: ${paths.output_dir}
  name: tensorboard
  version: ""
  log_graph: false
  default_hp_metric: false
