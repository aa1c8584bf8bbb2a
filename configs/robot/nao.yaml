# NAO legs (§VII), 11 independent joints. It has no skill yet: the NAO skills (nao_walk_left,
# nao_walk_right, nao_balance) come in a later issue, so training on it stops with that message.
defaults:
  - /skill@_global_.skill: null
  - _self_

name: nao
# the skills the robot will have, named in the error until they exist
planned_skills: [nao_walk_left, nao_walk_right, nao_balance]
