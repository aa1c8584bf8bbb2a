# §VII-C: stand on the left foot, the right foot at a target in x ∈ [−20, 20], y ∈ [−20, −5],
# z ∈ [0, 15] cm from the stance sole; cost: swing foot flat, torso upright, CoM over the stance
# sole, posture; unreachable, costly or unstable poses discarded. Its cost and sampler are Python
# code (torchmanifold/skills/nao.py): type python builds the registry's skill of this name.
name: nao_balance
robot: nao
type: python
