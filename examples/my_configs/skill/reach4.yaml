# Reach targets in a box with the tip's x, y, keeping a posture close to `centre`.
name: reach4
robot: planar4
task: {type: position, axes: [x, y]}
cost: {type: joint_quadratic, weights: [1, 1, 1, 1], centre: [0.3, 0.5, 0.5, 0.3]}
targets: {type: box, low: [0.2, 0.25], high: [0.5, 0.6]}
