# Data-parallel fitting on two CPU processes (useful with model.solver=autograd: each process
# takes its share of the edges; with "als" every process does the same full alternation).
defaults:
  - default

devices: 2
strategy: ddp
