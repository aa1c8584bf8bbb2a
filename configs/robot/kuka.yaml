# KUKA LWR, 7 revolute joints (§VI), J = 7. Default skill: kuka_tray.
name: kuka
urdf: package://torchmanifold/robots/urdf/kuka_lwr.urdf
root: base
tip: tip
skill: kuka_tray
# the model's defaults for this robot (configs/model/default.yaml reads them): the paper's d = 4,
# K = 20 (§VI-A1). The solution set of position targets is 3-dimensional; model.d=3 (or auto)
# plans more accurately (README).
model_defaults:
  d: 4
  num_kernels: 20
