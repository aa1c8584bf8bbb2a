# @package _global_
# The KUKA tray experiment (§VI):  python train.py experiment=kuka
defaults:
  - override /robot: kuka     # its default skill is kuka_tray

model:
  d: 4
  num_kernels: 20
