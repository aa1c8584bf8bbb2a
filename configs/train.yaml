# Train the tangent-space model of a skill manifold (lightning-hydra-template style).
#
#   python train.py                                   # arm3 / arm3_min_norm, d=2, K=10
#   python train.py robot=kuka model.d=4 model.num_kernels=20
#   python train.py robot=arm3 skill=arm3_weighted model.d=auto
#   python train.py experiment=kuka
#   python train.py skill=lasa skill.shape=Snake      # demonstrations: no robot (d=1, K=20)
#   python train.py skill=pick_place
#   python train.py --config-dir DIR robot=my_arm skill=my_reach   # your own robot (README)
#
# robot/<name>.yaml names a URDF and its chain (and its default skill, `skill:`);
# skill/<name>.yaml names the robot, the task, the cost and the targets. The shipped skills are
# package data (torchmanifold/configs/skill/, found through hydra.searchpath below). `skill=<name>`
# chooses the skill; without it the robot's `skill` is read from skill/<that>.yaml on the search
# path; a skill of another robot is rejected.
#
# Every key is typed: the structured configs of torchmanifold/pipeline/schema.py (TrainConfig and
# one dataclass per group; the skill's is torchmanifold/skills/schema.py) are merged first, so
# an unknown key or a value of the wrong type stops the run before any work, naming the key.
defaults:
  - schema: train        # TrainConfig: the structured config every config below is merged onto
  - base                 # the groups (robot, skill, model, ...) and blocks (data, eval, paths)
  - _self_

task_name: train

# the browser 3-D viewer (pip install -e ".[viz]"): the training states' tip positions and the
# robot moving along a few geodesics of the fitted model, after the checkpoint is written
viewer:
  serve: false           # true: serve it at a printed URL until Ctrl-C
  port: null             # null: a free port
  host: 127.0.0.1        # 0.0.0.0: reachable from other machines
  record: null           # a file (.html plays in a browser without Python, or .viser)
  baseline: auto         # the ghost: auto (= straight), straight, initial, oracle, none

hydra:
  searchpath:
    - pkg://torchmanifold.configs   # the shipped skill configs (skill/<name>.yaml)
