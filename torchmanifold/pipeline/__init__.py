"""The training pipeline behind ``train.py``: config -> data -> graph -> Lightning fit ->
checkpoint, TensorBoard logs and a figure of the learnt tangent field.

``run(cfg)`` is the whole of ``python train.py``; the other modules are its parts:

- :mod:`.config`: building the robot and skill from their configs (the search path, the
  robot's default skill, the reach probe) and checking the model settings;
- :mod:`.heldout`: the held-out set the tangent error is measured on;
- :mod:`.logging`: TensorBoard extras (d-selection table, held-out error, hyperparameters, figure);
- :mod:`.viz`: :func:`tangent_figure`, :func:`geodesic_figure`;
- :mod:`.callbacks`: a progress printer for the Lightning loop.

``plan.run(cfg)`` (:mod:`.plan`) is the whole of ``python plan.py``: geodesics planned with a
trained model (training one first when there is no checkpoint).
"""
from .config import PipelineConfigError, resolve, resolve_skill
from .train import format_summary, run
from .viz import geodesic_figure, tangent_figure

__all__ = ["PipelineConfigError", "resolve", "resolve_skill", "run", "format_summary", "tangent_figure",
           "geodesic_figure"]
