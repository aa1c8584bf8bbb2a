"""Constrained geodesics that avoid obstacles on the learnt manifold (§IV-B, Algorithm 2, Figs. 3–4).

``tm.geodesic(model, start, goal, obstacles=tm.Obstacles(...))`` plans the free geodesics and
bends them around the obstacles. One module per concept:

- :mod:`.spec` — :class:`Obstacles`, the one ``obstacles=`` argument (points or shapes, mode,
  task map, clearance, links), checked at construction; :mod:`.settings` —
  :class:`ObstacleSettings`, the solver's settings.
- :mod:`.shapes`, :mod:`.links` — task-space :class:`Sphere` / :class:`Box` shapes and the robot
  as a chain of link capsules (fk mode).
- :mod:`.problem` — the obstacles checked against the model and the queries
  (:func:`prepare`), and their terms.
- :mod:`.clearance` — the clearance of the continuous path (points: every segment to every
  obstacle point; fk: the link capsules of every pose sampled along every segment).
- :mod:`.avoid` — Algorithm 2, the paper's spring system.
- :mod:`.detours` — the cleared path smoothed on the manifold with the clearance as a constraint.
- :mod:`.free_graph` — the side choice: a path over the free training states where the direct
  detour does not come clear.
- :mod:`.solver` — the obstacle solver over the free one (:func:`constrained_geodesic`,
  :func:`bend`) and the check of given paths (:func:`path_clearance`).

Two kinds of obstacles (``Obstacles.mode``):

- ``"points"`` (the paper's): obstacle points O in state space, (M, D) for all queries or
  (B, M, D) per query. Task-space shapes become such points by sampling the solid (its surface
  and interior) and mapping every sample onto the manifold with :func:`manifold_ik`
  (:mod:`~torchmanifold.planning.ik`) — the "no-go patch" M ∩ O. With shapes the path is clear
  only when, besides, the task point of the continuous path stays outside every shape.
- ``"fk"`` (beyond the paper): the shapes' signed distance to the robot through forward
  kinematics — for a Skill of a shipped robot the capsules along all its links, else the task
  map's points.

The clearance is a distance the caller gives (``Obstacles.clearance``), independent of the
number of waypoints: in points mode a state-space distance r (default: the training states'
mean nearest-neighbour distance, ``model.mean_nearest_distance``); in fk mode the task-space
margin (default ``ObstacleSettings.margin``).
"""
from ..ik import ManifoldIKResult, link_points, manifold_ik, task_jacobian
from .avoid import avoid
from .links import LinkChain
from .problem import ObstacleProblem, prepare, shape_points
from .settings import ObstacleSettings
from .shapes import Box, Sphere
from .solver import ConstrainedGeodesicResult, bend, constrained_geodesic, path_clearance
from .spec import LINKS, MODES, Obstacles

__all__ = ["Box", "ConstrainedGeodesicResult", "LINKS", "LinkChain", "MODES", "ManifoldIKResult",
           "ObstacleProblem", "ObstacleSettings", "Obstacles", "Sphere", "avoid", "bend",
           "constrained_geodesic", "link_points", "manifold_ik", "path_clearance", "prepare",
           "shape_points", "task_jacobian"]
