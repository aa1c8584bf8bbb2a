# Plan geodesics on a learnt skill manifold (§IV-A):
#
#   python plan.py                             # arm3: train a model, plan 10 random queries
#   python plan.py checkpoint=outputs/train/<date>/<time>/checkpoints/model.pt
#   python plan.py --config-dir DIR checkpoint=PATH   # your own robot: no robot=/skill= needed
#   python plan.py robot=kuka queries.n=8      # the KUKA tray skill
#   python plan.py queries.mode=targets 'queries.start=[[0.3,0.2],[0.2,0.6]]' \
#                  'queries.goal=[[0.5,0.6],[0.55,0.15]]'        # task-space targets (oracle)
#   python plan.py queries.mode=states 'queries.start=[-0.645,1.208,1.848]' \
#                  'queries.goal=[0.037,0.846,0.823]'            # joint states (radians)
#
# It holds train.yaml's settings (both read configs/base.yaml): the same robot / skill / model / trainer / logger / callbacks /
# experiment groups and defaults, so `python plan.py robot=kuka` plans on the skill that
# `python train.py robot=kuka` trains. Those settings are used when there is no checkpoint
# (checkpoint=null): a model is trained first, into <run dir>/train/ (checkpoints/model.pt,
# its figure and TensorBoard logs), and planned on. A checkpoint written by train.py brings its
# own robot and skill (the configs it was trained with, its URDF by absolute path and content
# hash): no robot=/skill= needed, and one that contradicts the checkpoint is an error; a URDF
# changed since training is an error too. Older checkpoints: the model's skill, robot and state
# dimension must match the configured ones.
#
# Outputs in Hydra's run dir, outputs/plan/<date>/<time>/: paths.npz, summary.json, paths.png,
# tensorboard/ (logger=tensorboard), plan.log.
defaults:
  - schema: plan         # PlanConfig: train.yaml's keys and the planner's
  - base                 # the groups and blocks train.yaml has (configs/base.yaml)
  - _self_

task_name: plan

# a model.pt written by train.py (or TangentSpaceModel.save), or a run dir holding
# checkpoints/model.pt; null: train one first with the settings above
checkpoint: null

queries:
  # "random": n start/goal pairs of oracle solutions for targets drawn by the skill's sampler;
  # "targets": task-space start/goal targets (lists of m numbers, or lists of such lists),
  #            turned into states by the oracle; a target it cannot reach is an error;
  # "states": explicit start/goal joint states (lists of D numbers, or lists of such lists).
  mode: random
  n: 10                  # queries (random)
  seed: 0                # seed of the sampled targets and of the oracle's random starts
  start: null            # targets / states
  goal: null

num_points: 20           # T waypoints per path, endpoints included

# overrides of tm.GeodesicSettings (any of its fields but num_points); null keeps the
# library's default, given in the comment
geodesic:
  init: null             # "algorithm1" (the paper's growth from both ends) or "straight"
  max_iter: null         # 100 optimisation iterations at most
  tol: null              # 1e-7 (float64) / 1e-4 (float32): step tolerance per segment length
  retraction_steps: null # 1 Gauss-Newton step on err_M after each length step
  step_length: null      # ℓ of Algorithm 1: the model's mean neighbour distance
  max_init_steps: null   # 1000 growth steps of Algorithm 1 at most
  support_radius: null   # 2.0: flag a query as extrapolation beyond this many ℓ from the data

# minimum-jerk time parameterisation written beside the paths; null: none
duration: 2.0            # seconds per path
time_samples: 50         # S samples of states and velocities

# task-space obstacles (Algorithm 2, §IV-B), in the skill's task space (m = 2 for arm3: x, y;
# m = 3 for kuka: the flange position), e.g.
#   'obstacles=[{type: sphere, center: [0.3, 0.45], radius: 0.08}]'
#   'obstacles=[{type: box, center: [0.45, 0.0, 0.7], half_extents: [0.05, 0.05, 0.05]}]'
# []: none (plain geodesics)
obstacles: []
obstacle_mode: points    # "points": shapes sampled and mapped onto the manifold (the paper's);
                         # "fk": signed distance of the tip through forward kinematics
obstacle: {}             # overrides of tm ObstacleSettings: beta, step, max_iter, smoothing,
                         # tol, length, rest_length, margin, num_samples, seed, ...

figure: true             # paths.png (and in TensorBoard)

# the browser 3-D viewer (pip install -e ".[viz]"): the robot moving along each geodesic, the
# straight line in joint space as a ghost, tip traces, obstacles, the training data
viewer:
  serve: false           # true: serve the plan at a printed URL until Ctrl-C
  port: null             # null: a free port
  host: 127.0.0.1        # 0.0.0.0: reachable from other machines
  record: null           # a file (.html plays in a browser without Python, or .viser): an
                         # offline recording of every query, written without blocking
  baseline: auto         # the ghost: auto (the plain geodesic with obstacles, else straight),
                         # straight, initial, unconstrained, oracle (its optima at the waypoints), none

hydra:
  searchpath:
    - pkg://torchmanifold.configs   # the shipped skill configs (skill/<name>.yaml)
