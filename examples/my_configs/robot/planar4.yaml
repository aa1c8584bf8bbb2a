# A robot the package does not ship: the planar 4-link arm of examples/planar4.urdf.
#   python train.py --config-dir examples/my_configs robot=planar4 skill=reach4
name: planar4
urdf: ../../planar4.urdf   # relative to this file's directory (then to the working directory)
root: base                 # link every pose is expressed in
tip: tip                   # end-effector link
skill: reach4              # the robot's default skill (skill=... overrides it)
