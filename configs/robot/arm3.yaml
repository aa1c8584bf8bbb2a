# Planar 3-link arm (§V), J = 3. Default skill: arm3_min_norm (override with skill=<name>).
defaults:
  - /skill@_global_.skill: arm3_min_norm
  - _self_

name: arm3
