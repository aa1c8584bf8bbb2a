# §V-B1: min ||w ∘ q||², w = (4, 2, 1) (so weights w² = 16, 4, 1); uniform targets in the upper
# half disc: the box x ∈ [−1, 1], y ∈ [0.05, 1] within radius 0.98 (the arm's full stretch,
# radius 1, is singular). Each rejection round draws 2n + 16 candidates.
name: arm3_weighted
robot: arm3
version: "1"
task: {type: position, axes: [x, y]}
cost: {type: joint_quadratic, weights: [16.0, 4.0, 1.0], centre: [0.0, 0.0, 0.0]}
targets: {type: box, low: [-1.0, 0.05], high: [1.0, 1.0], max_distance: 0.98, extra: 16}
