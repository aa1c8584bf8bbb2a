progress:
  _target_: torchmanifold.pipeline.callbacks.ObjectiveProgress
  every: 20            # print the objective every this many epochs
