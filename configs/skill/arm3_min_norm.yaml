# §V-A1: min ||q||² s.t. the tip reaches x; targets on a 21 × 31 grid (651 points), of which
# data.n are used for training and the rest are the held-out set.
name: arm3_min_norm      # tm.load_skill name
robot: arm3              # the robot it belongs to (checked against robot.name)
