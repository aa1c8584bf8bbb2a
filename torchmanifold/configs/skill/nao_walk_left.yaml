# §VII-A: the swing phase of steps of the left foot over the right stance foot (10 poses a step,
# swing foot on a line with a sinusoidal lift; pelvis over the stance foot). data.n poses come
# from ⌈n / 10⌉ random steps; the weight-shift phase is NaoWalk.phase_skill("shift").
# Python code (torchmanifold/skills/nao.py): `factory` names the function that builds it.
name: nao_walk_left
robot: nao
type: python
factory: torchmanifold.skills.nao:nao_walk_left
