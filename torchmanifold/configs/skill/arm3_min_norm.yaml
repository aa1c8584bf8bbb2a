# §V-A1: min ||q||² s.t. the tip reaches x; targets on a 21 × 31 grid (651 points), of which
# data.n are used for training and the rest are the held-out set. The region y >= 0.1 keeps away
# from y = 0, where the mirror-symmetric optima tie.
name: arm3_min_norm      # cache files and checkpoints use it
robot: arm3              # the robot it belongs to (checked against robot.name)
version: "1"
task: {type: position, axes: [x, y]}
cost: {type: joint_quadratic, weights: [1.0, 1.0, 1.0], centre: [0.0, 0.0, 0.0]}
targets: {type: grid, low: [0.1, 0.1], high: [0.6, 0.7], num: [21, 31]}
