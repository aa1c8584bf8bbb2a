# The groups and blocks train.yaml and plan.yaml share (each names its own structured config
# first, schema: train / schema: plan, then this file). The keys, their types and meaning:
# torchmanifold/pipeline/schema.py (TrainConfig, DataConfig, EvalConfig, PathsConfig).
defaults:
  - robot: arm3
  - skill: null          # null: the robot config's `skill`
  - model: default
  - trainer: default
  - logger: tensorboard
  - callbacks: default
  - _self_
  - experiment: null

# seed of k-means, of the random restarts and of the held-out edge split
seed: 0
# a user error (exit code 2) shows its traceback too
debug: false

data:
  n: 100                 # training points (oracle solutions); demonstration skills use skill.per_demo
  seed: 0                # seed of the targets (or of the pool subsample) and the oracle's starts
  cache_dir: ${oc.env:TORCHMANIFOLD_DATA,data}
  progress: true         # the oracle's progress bar
  workers: 1             # oracle chunks solved at once in worker processes (same data as 1);
                         # with engine=ray the chunks in flight (1: one per Ray CPU)
  engine: local          # local (this machine) or ray (pip install 'torchmanifold[ray]')
  ray_address: null      # engine=ray: an existing cluster's address (null: a local Ray)
  refresh: false         # regenerate the dataset, replacing a cached file made with another key
  reach_check: 16        # probe this many targets with the oracle first: < 50 % reachable is an
                         # error naming the share (skills given by config; 0: no probe)

eval:
  # held-out tangent error: "pool" = the skill's pool points not used for training
  # (arm3_min_norm's grid, a targets file), "edges" = a random share of the neighbour pairs kept
  # out of training, "between" = demonstrations resampled halfway between the training points
  # (their consecutive pairs); "auto" = pool when the skill has one, between for demonstrations,
  # edges otherwise; "none" = skip.
  heldout: auto
  heldout_fraction: 0.1  # share of the edges held out ("edges")
  figure: true           # tangent-field figure (PNG beside the checkpoint and in TensorBoard)
  figure_points: 400     # at most this many states get arrows

paths:
  output_dir: ${hydra:runtime.output_dir}
  checkpoint: ${paths.output_dir}/checkpoints/model.pt

hydra:
  job:
    chdir: false         # keep the working directory, so ./data is the repository's data/
  job_logging:
    # Lightning gives its loggers their own console handlers (train.py imports it first, so
    # that configuring the loggers here removes them); their records then go once through
    # Hydra's console and train.log handlers.
    loggers:
      lightning: {propagate: true}
      lightning.pytorch: {propagate: true}
      lightning.fabric: {propagate: true}
  run:
    dir: outputs/${task_name}/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: multirun/${task_name}/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}
