# §VII-A: the swing phase of steps of the right foot over the left stance foot.
# Python code (torchmanifold/skills/nao.py): `factory` names the function that builds it.
name: nao_walk_right
robot: nao
type: python
factory: torchmanifold.skills.nao:nao_walk_right
