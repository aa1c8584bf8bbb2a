import torch

import torchmanifold as tm

torch.manual_seed(0)

# robots: URDF -> batched kinematics (arm3, kuka, nao, or tm.Robot.from_urdf(path, root, tip))
robot = tm.load_robot("arm3")
q = torch.zeros(4, robot.dof, dtype=torch.float64)          # (B, J) joint states
pose, tip = robot.fk(q), robot.position(q)                   # (B, 4, 4), (B, 3)
jac, com = robot.jacobian(q), robot.com(q)                   # (B, 6, J), (B, 3)

# skills: a task cost + targets; the oracle resolves the redundancy (min J(q) s.t. f(q) = x)
skill = tm.load_skill("arm3_weighted")                       # also arm3_min_norm, kuka_tray, ...
x = skill.sample(3, torch.Generator().manual_seed(0))        # (B, m) task-space targets
sol = skill.solve(x)                                         # sol.q (B, D), sol.ok (B,)
data = skill.dataset(n=60, seed=0)                           # data.q (N, D); cached in ./data

# the manifold: a tangent-space model H(q) (B, D) -> (B, D, d), an nn.Module
model = tm.fit_manifold(data, d=2, num_kernels=10, seed=0)
basis = model(data.q[:5])                                    # (5, D, d) tangent bases
proj = model.projector(data.q[:5])                           # (5, D, D) projectors onto them
model.save("model.pt")
model = tm.TangentSpaceModel.load("model.pt")

# planning: geodesics between on-manifold states, one batched call
start, goal = data.q[:4], data.q[-4:]                        # (B, D) each
res = tm.geodesic(model, start, goal, num_points=20)
print("lengths", res.length, "converged", res.converged)    # res.path (B, T, D)
path = tm.resample_path(res.path, 50)                        # evenly spaced by arc length
traj = tm.time_parameterise(res.path, 2.0)                   # minimum-jerk timing over 2 s
q_ref, qd_ref = traj.at(1.0)                                 # reference state, velocity at t = 1 s

# projection and the manifold metric for off-manifold states
off = start + 0.05 * torch.randn_like(start)
on = tm.project(model, off)                                  # (B, D) closest on-manifold states
pres = tm.projection(model, off)                             # ... with .distance, .converged
dist = tm.manifold_distance(model, off)                      # (B,) the paper's manifold metric
naive = tm.centre_distance(model, off)                       # (B,) the naive one

# obstacles: state-space points, or a task-space shape mapped onto the manifold
blocker = res.path[0, 10:11]                                 # (M, D) a point on the first path
avoid = tm.geodesic(model, start[:1], goal[:1], num_points=20, obstacles=blocker)
ball = tm.Sphere(center=robot.position(res.path[0, 10:11])[0, :2], radius=0.05)
around = tm.geodesic(model, start[:1], goal[:1], num_points=20,
                     obstacles=tm.Obstacles(shapes=[ball], task=skill, mode="points"))
print("cleared", avoid.clear, around.clear, "min clearance", around.min_clearance)

# control: follow the plan, project back and replan after a push
ctrl = tm.ManifoldController(model, skill=skill)
out = tm.rollout(ctrl, start, goal, perturbation=tm.Perturbation(size=0.2, time=0.25))
naive_plan = tm.quintic(start, goal, 2.0)                    # the joint-space baseline
print("rollout reached", out.reached, "final error", out.final_error)
