# @package _global_
# Weighted reaching on the planar arm (§V-B) with the dimension chosen by cross-validation:
#   python train.py experiment=arm3_weighted
defaults:
  - override /skill: arm3_weighted

model:
  d: auto
