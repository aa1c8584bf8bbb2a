# §VII-C: stand on the left foot, the right foot at a target in x ∈ [−20, 20], y ∈ [−20, −5],
# z ∈ [0, 15] cm from the stance sole; cost: swing foot flat, torso upright, CoM over the stance
# sole, posture; unreachable, costly or unstable poses discarded. Its cost and sampler are Python
# code (torchmanifold/skills/nao.py): `factory` names the function that builds it.
name: nao_balance
robot: nao
type: python
factory: torchmanifold.skills.nao:nao_balance
