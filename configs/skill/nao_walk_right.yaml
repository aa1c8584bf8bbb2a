# §VII-A: the swing phase of steps of the right foot over the left stance foot.
name: nao_walk_right
robot: nao
