# §VII-A: the swing phase of steps of the right foot over the left stance foot.
# Python code (torchmanifold/skills/nao.py): type python builds the registry's skill of this name.
name: nao_walk_right
robot: nao
type: python
