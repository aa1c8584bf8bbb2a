# §VI-A: min J1 + J2 s.t. the flange reaches x (carrying a tray flat): J1 = Σ 0.1 q², J2 = pitch²
# + roll² of the flange. Targets in a box in front of the robot at least 0.5 m from the shoulder
# (closer ones fold the arm onto a second branch of optima); the oracle also starts from q = 0.
name: kuka_tray
robot: kuka
version: "3"
task: {type: position}
cost:
  type: sum
  terms:
    - {type: joint_quadratic, weights: [0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1],
       centre: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]}
    - {type: tip_orientation, angles: [roll, pitch]}
targets: {type: box, low: [0.25, -0.35, 0.5], high: [0.6, 0.35, 0.95],
          centre: [0.0, 0.0, 0.3105], min_distance: 0.5}
oracle: {starts: 16}
initial: zeros
