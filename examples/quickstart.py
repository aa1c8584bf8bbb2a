import torchmanifold as tm

skill = tm.load_skill("arm3_min_norm")                     # planar 3-link arm, min ||q||² (§V-A)
data = skill.dataset(n=100, seed=0)                        # (N, D) oracle solutions, cached
model = tm.fit_manifold(data, d=2, num_kernels=10)         # a TangentSpaceModel (nn.Module)
start, goal = data.q[:4], data.q[-4:]                      # (B, D) states on the manifold
res = tm.geodesic(model, start, goal, num_points=20)       # one batched call: res.path (B, T, D)
traj = tm.time_parameterise(res.path, 2.0)                 # minimum-jerk timing over 2 s
q_ref, qd_ref = traj.at(1.0)                               # reference state and velocity at 1 s
print("path", tuple(res.path.shape), "converged", bool(res.converged.all()))
