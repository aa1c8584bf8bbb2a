"""The obstacle study's queries (:mod:`.obstacles`): per skill its setup, and batches of queries
whose unconstrained geodesics run through a sphere built on them, with neither endpoint within
the clearance of it (every link in fk mode, every mapped obstacle point in points mode)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from ..planning.api import geodesic
from ..planning.obstacles import Obstacles, ObstacleSettings, Sphere, prepare
from ..planning.obstacles.links import link_chain
from .geodesic_accuracy import query_states


@dataclass(frozen=True)
class Setup:
    name: str
    train_points: int
    d: int
    kernels: int
    queries: int
    r_max: float
    r_min: float
    rmse_stride: int


FULL = {
    "arm3_weighted": Setup("arm3_weighted", 100, 2, 10, 50, 0.10, 0.04, 1),
    "kuka_tray": Setup("kuka_tray", 500, 3, 20, 50, 0.06, 0.03, 3),
}
QUICK_QUERIES = 8
T = 20


def obstacle_settings() -> ObstacleSettings:
    """The study's obstacle solver settings (the defaults)."""
    return ObstacleSettings()


def _room(setup: Setup, centre: torch.Tensor, radius: torch.Tensor) -> torch.Tensor:
    """(B, m), (B,) -> (B,) bool: the sphere grown by 2 r lies in the data's region."""
    grown = 3.0 * radius
    if setup.name == "arm3_weighted":
        return centre.norm(dim=-1) + grown <= 0.97
    from ..skills.registry import skill_config

    box = skill_config("kuka_tray")["targets"]
    lo = torch.tensor(box["low"], dtype=centre.dtype) - 0.05
    hi = torch.tensor(box["high"], dtype=centre.dtype) + 0.05
    return ((centre - grown[:, None] >= lo) & (centre + grown[:, None] <= hi)).all(-1)


def endpoint_distance(skill, q: torch.Tensor, centre: torch.Tensor) -> torch.Tensor:
    """(S, D) states, (S, m) centres -> (S,) the smallest task distance from the centre to the
    robot at q: to every link segment (base to tip,
    :func:`~torchmanifold.planning.obstacles.links.link_chain`) where the skill's task point is
    its robot's tip, else to the task point."""
    chain = link_chain(skill, q)
    if chain is None:
        return (skill.task(q) - centre).norm(dim=-1)
    with torch.no_grad():
        pts = chain(q)                                                   # (S, P, m)
    a, b = pts[:, :-1], pts[:, 1:]
    ab = b - a
    t = (((centre[:, None] - a) * ab).sum(-1) / (ab * ab).sum(-1).clamp_min(1e-300)).clamp(0, 1)
    near = a + t[..., None] * ab
    return ((centre[:, None] - near).norm(dim=-1) - chain.radius.to(pts)).amin(-1)


def place_sphere(setup: Setup, skill, start, goal, task, margin: float):
    """The sphere of one batch of candidate queries, and why a candidate is skipped.

    The centre is the task point of the path's middle (the mean of waypoints T/2 − 1 and T/2);
    the radius 0.4 × the smaller task distance of the centre to the start's and the goal's task
    points, capped at r_max and at (the smallest distance of the centre to any link of the robot
    at the start or the goal) − 2 × margin, so that both endpoints are outside the clearance with
    every link (a sphere that holds an endpoint within the clearance is not a planning query: the
    fixed endpoint cannot be moved out of it).

    Args:
        start, goal: (S, D); task: (S, T, m) the unconstrained paths' task points; margin: the
            fk clearance (task units).

    Returns:
        (centre (S, m), radius (S,), endpoint (S,) bool: skipped because the endpoints leave
        less than r_min, room (S,) bool: the grown sphere stays in the data's region).
    """
    t = task.shape[1]
    centre = 0.5 * (task[:, t // 2 - 1] + task[:, t // 2])
    ends = torch.minimum((task[:, 0] - centre).norm(dim=-1), (task[:, -1] - centre).norm(dim=-1))
    links = torch.minimum(endpoint_distance(skill, start, centre),
                          endpoint_distance(skill, goal, centre))
    radius = (0.4 * ends).clamp_max(setup.r_max)
    fits = radius >= setup.r_min
    radius = torch.minimum(radius, links - 2.0 * margin)
    endpoint = fits & (radius < setup.r_min)
    return centre, radius, endpoint, _room(setup, centre, radius.clamp_min(0.0))


def points_endpoint_inside(model, skill, start, goal, sphere, settings) -> torch.Tensor:
    """(B,) bool: points mode would flag ``endpoint_inside`` — a state-space obstacle point
    (the sphere's samples mapped onto the manifold, exactly as ``tm.geodesic`` maps them for
    this batch) within the clearance r of the start or the goal."""
    spec = Obstacles(shapes=[sphere], mode="points", task=skill, settings=settings)
    problem = prepare(model, spec, start)
    pts, mask, r = problem.points, problem.mask, problem.clearance
    ends = torch.stack([start, goal], 1)                                 # (B, 2, D)
    dist = torch.cdist(ends, pts).masked_fill(~mask[:, None], math.inf)  # (B, 2, M)
    return dist.amin((1, 2)) < r


def blocked_queries(skill, model, setup: Setup, n: int, g: torch.Generator, settings=None):
    """n queries whose unconstrained geodesics run through a sphere built on them
    (:func:`place_sphere`), neither endpoint within the clearance of it: in fk mode no link
    within the margin, in points mode no mapped obstacle point within r
    (:func:`points_endpoint_inside`, checked on the final batch since the samples depend on it).

    Returns:
        dict: start, goal (n, D); sphere centre (n, m), radius (n,); candidates tried;
        skipped_endpoint — candidates skipped because an endpoint (some link) would be within the
        margin of any sphere of at least r_min; skipped_points — because a mapped obstacle point
        lies within r of an endpoint; skipped_other — too short, no room for a detour, or not
        converged.
    """
    settings = settings or obstacle_settings()
    parts, tried, skipped_endpoint, have = [], 0, 0, 0

    def draw(need):
        nonlocal tried, skipped_endpoint, have
        s, e, _, _ = query_states(skill, "interpolation", max(8, 2 * need), g)
        tried += len(s)
        res = geodesic(model, s, e, num_points=T)
        task = skill.task(res.path.reshape(-1, s.shape[1])).reshape(len(s), T, -1)
        centre, radius, endpoint, room = place_sphere(setup, skill, s, e, task, settings.margin)
        keep = (radius >= setup.r_min) & room & res.converged
        skipped_endpoint += int((endpoint & res.converged).sum())
        parts.append((s[keep], e[keep], centre[keep], radius[keep]))
        have += int(keep.sum())

    skipped_points = 0
    for _ in range(12):
        if have < n:
            draw(n - have)
            continue
        pool = [torch.cat(x) for x in zip(*parts)]
        s, e, c, r = (x[:n] for x in pool)
        bad = points_endpoint_inside(model, skill, s, e, Sphere(c, r), settings)
        if not bool(bad.any()):
            return dict(start=s, goal=e, centre=c, radius=r, tried=tried,
                        skipped_endpoint=skipped_endpoint, skipped_points=skipped_points,
                        skipped_other=tried - have - skipped_endpoint)
        drop = torch.cat([bad, torch.zeros(len(pool[0]) - n, dtype=torch.bool)])
        skipped_points += int(bad.sum())
        parts = [tuple(x[~drop] for x in pool)]
        have -= int(bad.sum())
    raise RuntimeError(f"{skill.name}: only {have} of {tried} candidate queries are blocked "
                       f"with room for a detour and endpoints outside the clearance; {n} needed")


__all__ = ["FULL", "QUICK_QUERIES", "Setup", "T", "blocked_queries", "endpoint_distance",
           "obstacle_settings", "place_sphere", "points_endpoint_inside"]
