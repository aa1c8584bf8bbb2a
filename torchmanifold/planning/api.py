"""``tm.geodesic``: the one entry point of the geodesic planners. Without obstacles it is the
free solver (:func:`~torchmanifold.planning.geodesic.free_geodesic`); with
``obstacles=tm.Obstacles(...)`` the obstacle solver built on it
(:func:`~torchmanifold.planning.obstacles.constrained_geodesic`)."""
from __future__ import annotations

from .geodesic import GeodesicResult, GeodesicSettings, free_geodesic
from .obstacles import Obstacles, constrained_geodesic
from .obstacles.spec import SPELLING

#: keywords of the obstacle solver before :class:`Obstacles`, and their field now
OLD_KEYWORDS = {"obstacle_mode": "mode", "task": "task", "obstacle_settings": "settings",
                "clearance": "clearance", "link_points": "links", "link_radius": "link_radius",
                "obstacle_options": None}


def reject_old_keywords(where: str, keywords) -> None:
    """Raise a TypeError showing the :class:`Obstacles` spelling for any old obstacle keyword.

    Raises:
        TypeError: naming the keyword and its field of :class:`Obstacles`.
    """
    for name in keywords:
        if name in OLD_KEYWORDS:
            field = OLD_KEYWORDS[name]
            new = (f"obstacles=tm.Obstacles(..., {field}=...)" if field
                   else "obstacles=tm.Obstacles(...)")
            raise TypeError(f"{where}: the keyword {name}= is gone; the obstacles are one "
                            f"object: pass {new} ({SPELLING})")


def geodesic(model, start, goal, num_points: int | None = None, *,
             settings: GeodesicSettings | None = None, obstacles=None, initial=None,
             **overrides) -> GeodesicResult:
    """Geodesic paths on the learnt manifold between start and goal states (§IV-A), around
    obstacles when given (§IV-B, Algorithm 2).

    Args:
        model: a fitted :class:`~torchmanifold.TangentSpaceModel`.
        start: (B, D) start states (or (D,) for one query); float32 or float64, on any device.
        goal: (B, D) goal states, same dtype and device as ``start``.
        num_points: T waypoints including both ends (default 20).
        settings: :class:`GeodesicSettings`; keyword overrides (``max_iter=...``) replace fields.
        obstacles: None (the free solver), or a :class:`~torchmanifold.Obstacles`
            (``tm.Obstacles(points=o)``, ``tm.Obstacles(shapes=[...], task=skill, ...)``).
            A tensor of state-space points is taken as ``tm.Obstacles(points=obstacles)``.
        initial: optional (B, T, D) initial paths from start to goal, optimised instead of
            Algorithm 1's (:func:`~torchmanifold.planning.geodesic.free_geodesic`).

    Returns:
        GeodesicResult: (path (B, T, D), length, converged, iterations,
        manifold_error, support_distance, extrapolation, at_limit, per query); with obstacles a
        :class:`~torchmanifold.planning.obstacles.ConstrainedGeodesicResult` (also
        unconstrained, clear, min_clearance, clearance, endpoint_inside, ...). Its tensors are
        in ``start``'s dtype, on its device. Every path starts at ``start`` and ends at
        ``goal`` exactly, and with joint limits on the model every waypoint lies within them.

    Raises:
        ValueError: a wrong shape or dimension, NaN/Inf, mismatched dtypes or devices,
            num_points < 2, a setting out of range, a start or goal outside the model's joint
            limits, or obstacles that do not fit the model (naming the field).
        TypeError: an obstacle keyword of the old spelling (``obstacle_mode=``, ``task=``,
            ``obstacle_settings=``, ``clearance=``, ``link_points=``, ``link_radius=``),
            ``obstacles`` that are neither Obstacles nor a tensor of points, or an override
            that is no field of the settings.
    """
    reject_old_keywords("geodesic", overrides)
    if obstacles is None:
        return free_geodesic(model, start, goal, num_points, settings=settings, initial=initial,
                             **overrides)
    return constrained_geodesic(model, start, goal, Obstacles.of(obstacles), num_points,
                                settings=settings, initial=initial, **overrides)


__all__ = ["OLD_KEYWORDS", "geodesic", "reject_old_keywords"]
