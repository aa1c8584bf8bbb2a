# Data-parallel fitting on two CPU processes (gloo): each process holds its share of the neighbour
# pairs. With model.solver=als (the default) every sum over pairs is all-reduced, so both fit the
# one-process Θ (to rounding); with autograd (L-BFGS, full batch) each takes its share of the pairs
# and Lightning all-reduces the gradients, again the one-process Θ (to 1e-6; Adam: its minibatches).
defaults:
  - default

devices: 2
strategy: ddp
