"""The paper's experiments, one module each, runnable as ``python -m torchmanifold.experiments.<name>``
(``--quick`` for a small version). Each prints its table and writes ``results/<name>.json`` (a
list of rows of plain numbers and strings, with the settings used) and its figures beside it.

- ``geodesic_accuracy``: §V-A3, Fig. 9 — waypoint RMSE of geodesics against the oracle,
  interpolating and extrapolating, beside the straight line in joint space, and planning time.
- ``obstacles``: §IV-B, §V-B3, Fig. 11 — blocked queries cleared by Algorithm 2, with obstacles
  mapped onto the manifold (``points``) or through forward kinematics (``fk``).
- ``manifold_metric``: §IV-C, Figs. 7 and 12 — the manifold metric against the naive one and the
  true distance to the oracle's solutions; projections of random states against the oracle.
- ``projection_accuracy``: §IV-C — projections of random states against the oracle, and
  idempotence, for arm3 and KUKA.
- ``table1``: §V-C, §VI-A2, Table I, Figs. 13 and 15 — true costs of the manifold controller and
  the quintic planner, unperturbed and perturbed.
- ``lasa_protocol``: §VIII on the LfD community's protocol — the 30 LASA shapes with held-out
  demonstrations, DTW, Fréchet, area, velocity error and arrival from any start, against GMR,
  DMP and ProMP.
"""
