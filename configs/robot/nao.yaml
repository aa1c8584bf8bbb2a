# NAO legs (§VII), 11 independent joints (RHipYawPitch tied to LHipYawPitch). Default skill:
# nao_balance; also nao_walk_left, nao_walk_right (the swing phase of steps).
defaults:
  - /skill@_global_.skill: nao_balance
  - _self_

name: nao
# the paper's walking manifolds use d = 4, K = 20 (§VII-A2); the balance manifold's d and K come
# from cross-validation (python -m torchmanifold.experiments.table2 prints them)
model_defaults:
  d: 4
  num_kernels: 20
