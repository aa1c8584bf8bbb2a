# A 7-DoF arm the package does not ship (examples/arm7.urdf):
#   python train.py --config-dir examples/my_configs robot=arm7 skill=reach7 model.d=auto
name: arm7
urdf: ../../arm7.urdf      # relative to this file's directory (then to the working directory)
root: base
tip: tip
skill: reach7
