"""The paper's experiments, one module each, runnable as ``python -m torchmanifold.experiments.<name>``
(``--quick`` for a small version). Each prints its table and writes ``results/<name>.json`` (a
list of rows of plain numbers and strings, with the settings used) and its figures beside it.

- ``geodesic_accuracy``: §V-A3, Fig. 9 — waypoint RMSE of geodesics against the oracle,
  interpolating and extrapolating, beside the straight line in joint space, and planning time.
"""
