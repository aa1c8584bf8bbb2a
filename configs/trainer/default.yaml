_target_: lightning.pytorch.Trainer

accelerator: cpu
devices: 1
strategy: auto

max_epochs: ${model.max_iter}
min_epochs: 1
default_root_dir: ${paths.output_dir}
log_every_n_steps: 1
# the pipeline saves the TangentSpaceModel itself (checkpoints/model.pt)
enable_checkpointing: false
enable_model_summary: false
enable_progress_bar: false     # one batch per ALS epoch: callbacks.progress prints instead
deterministic: false
