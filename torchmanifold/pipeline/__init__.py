"""The training pipeline behind ``train.py``: config -> data -> graph -> Lightning fit ->
checkpoint, TensorBoard logs and a figure of the learnt tangent field.

``run(cfg)`` is the whole of ``python train.py``; the other modules are its parts:

- :mod:`.schema`, :mod:`.plan_schema`: the structured configs (one dataclass per group and
  block; :mod:`.store` registers them in Hydra's ConfigStore) and :func:`~.schema.check`;
- :mod:`.cli`: ``hydra.main`` for train.py / plan.py, config mistakes exiting with status 2;
- :mod:`.config`: building the robot and skill from their configs (the search path, the
  robot's default skill, the reach probe);
- :mod:`.heldout`: the held-out set the tangent error is measured on;
- :mod:`.logging`: TensorBoard extras (d-selection table, held-out error, hyperparameters, figure)
  and :func:`~.logging.quiet_lightning` (the console shows the library's lines);
- :mod:`.viz`: the figures (:func:`tangent_figure`, :func:`geodesic_figure`, obstacles);
- :mod:`.callbacks`: a progress printer for the Lightning loop.

``plan.run(cfg)`` (:mod:`.plan`) is the whole of ``python plan.py``: geodesics planned with a
trained model (training one first when there is no checkpoint), with :mod:`.queries` and
:mod:`.checkpoint`.

The names below load on first access, so ``from torchmanifold.pipeline import
PipelineConfigError`` costs neither Lightning nor matplotlib. Importing the package installs
:func:`~.logging.quiet_lightning`'s filter: a pipeline run's console shows the library's lines,
not Lightning's accelerator banners and tips.
"""
from .._lazy import lazy_names

from .heldout import split_edges
from .logging import quiet_lightning

quiet_lightning()

_LAZY = {"PipelineConfigError": ".schema", "resolve": ".config", "resolve_skill": ".config",
         "run": ".train", "format_summary": ".train", "tangent_figure": ".viz.tangents",
         "geodesic_figure": ".viz.geodesics"}

__all__ = ["PipelineConfigError", "resolve", "resolve_skill", "run", "format_summary",
           "tangent_figure", "geodesic_figure", "split_edges"]


__getattr__, __dir__ = lazy_names(__name__, _LAZY, globals(), __all__)
