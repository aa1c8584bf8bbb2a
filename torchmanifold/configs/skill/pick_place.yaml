# The pick-and-place demonstrations (§VIII-C; 5 demonstrations, 3-D), learnt as in the LfD
# experiments: 100 points per demonstration, the temporal-link radius graph, d = 1, K = 5 (the
# paper's). No robot, no oracle (the robot config is not used).
#   python train.py skill=pick_place
type: demonstrations
source: pick_place
name: pick_place
per_demo: 100
radius: 1.0e-6
model_defaults: {d: 1, num_kernels: 5}
