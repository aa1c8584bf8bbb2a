from pathlib import Path

import torch

import torchmanifold as tm

urdf = Path(__file__).with_name("planar4.urdf")            # your URDF: any path
robot = tm.Robot.from_urdf(urdf, "base", "tip", name="planar4")
skill = tm.skill_from_config({"name": "reach4", "robot": "planar4",
                           "task": {"type": "position", "axes": ["x", "y"]},
                           "cost": {"type": "joint_quadratic", "weights": [1, 1, 1, 1],
                                    "centre": [0.3, 0.5, 0.5, 0.3]},
                           "targets": {"type": "box", "low": [0.2, 0.25], "high": [0.5, 0.6]}},
                          robot)
# or any cost and sampler as Python callables:
c = torch.tensor([0.3, 0.5, 0.5, 0.3], dtype=torch.float64)
lo, hi = torch.tensor([0.2, 0.25], dtype=torch.float64), torch.tensor([0.5, 0.6], dtype=torch.float64)
own = tm.Skill(robot, cost=lambda q: (q - c.to(q)).pow(2).sum(-1),
               sampler=lambda n, g: lo + (hi - lo) * torch.rand(n, 2, generator=g, dtype=torch.float64),
               task=lambda q: robot.position(q)[:, :2], name="reach4_py", version="1")

data = skill.dataset(n=100, seed=0)                        # oracle solutions, cached in data/
model = tm.fit_manifold(data, d=2, num_kernels=10, seed=0)
start, goal = skill.solve(torch.tensor([[0.25, 0.3], [0.45, 0.55]], dtype=torch.float64)).q
res = tm.geodesic(model, start[None], goal[None], num_points=20)   # res.path: (1, 20, 4)
print("path", tuple(res.path.shape), "converged", bool(res.converged), "at_limit", bool(res.at_limit))
print("same cost", bool(torch.allclose(own.cost(data.q), skill.cost(data.q))))
