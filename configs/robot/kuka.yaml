# KUKA LWR, 7 revolute joints (§VI), J = 7. Default skill: kuka_tray.
defaults:
  - /skill@_global_.skill: kuka_tray
  - _self_

name: kuka
