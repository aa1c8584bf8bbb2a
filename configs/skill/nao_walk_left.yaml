# §VII-A: the swing phase of steps of the left foot over the right stance foot (10 poses a step,
# swing foot on a line with a sinusoidal lift; pelvis over the stance foot). data.n poses come
# from ⌈n / 10⌉ random steps; the weight-shift phase is NaoWalk.phase_skill("shift").
# Python code (torchmanifold/skills/nao.py): type python builds the registry's skill of this name.
name: nao_walk_left
robot: nao
type: python
