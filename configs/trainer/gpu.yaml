# Fitting on one GPU: `python train.py trainer=gpu`. The LightningModule's buffers (the edges'
# features and differences) and Θ move to the GPU with the module; the ALS solver's state is
# made from them there, and the fitted model comes back to the data's device (CPU).
# `accelerator: auto` picks a GPU when there is one and the CPU otherwise.
defaults:
  - default

accelerator: gpu
devices: 1
