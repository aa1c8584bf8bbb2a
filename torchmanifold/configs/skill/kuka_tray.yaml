# §VI-A: min J1 + J2 s.t. the flange reaches x (carrying a tray flat): J1 = Σ 0.1 q², J2 = pitch²
# + roll² of the flange. Targets in a box in front of the robot at least 0.5 m from the shoulder
# (closer ones fold the arm onto a second branch of optima: the elbow at its −120° limit, twice
# the cost, so the optima would jump there and the data would not be one smooth manifold;
# unreachable targets are discarded by the oracle); the oracle also starts from q = 0.
# The weight 0.1 of J1 (§VI-A leaves it open) makes keeping the tray flat the dominant term, as
# in the paper's Table I (J2 ≈ 0.012 against J1 ≈ 0.7 on the manifold): the oracle's optima then
# have J1 ≈ 0.44, J2 ≈ 0.017, a mean tilt of 0.13 rad. With weight 1 the optima tilted the tray
# by 0.85 rad on average — no longer a tray-carrying skill.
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
