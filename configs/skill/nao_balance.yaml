# §VII-C: stand on the left foot, the right foot at a target in x ∈ [−20, 20], y ∈ [−20, −5],
# z ∈ [0, 15] cm from the stance sole; cost: swing foot flat, torso upright, CoM over the stance
# sole, posture; unreachable, costly or unstable poses discarded.
name: nao_balance
robot: nao
