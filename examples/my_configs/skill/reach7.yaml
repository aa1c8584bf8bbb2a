# Reach targets in a box in front of the arm with the tip, keeping a posture close to `centre`.
name: reach7
robot: arm7
task: {type: position}
cost: {type: joint_quadratic, weights: [1, 1, 1, 1, 1, 1, 1],
       centre: [0.0, 0.4, 0.0, 0.8, 0.0, 0.4, 0.0]}
targets: {type: box, low: [0.25, -0.2, 0.35], high: [0.45, 0.2, 0.65]}
