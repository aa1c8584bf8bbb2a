# Planar 3-link arm (§V), J = 3. Default skill: arm3_min_norm (override with skill=<name>).
# The same schema as a user's robot (README "Your own robot"): urdf (absolute, relative to this
# file's directory, or package://<python package>/<path>), root and tip links, optional joints /
# fixed / ties, the default skill, and the model's defaults.
name: arm3
urdf: package://torchmanifold/robots/urdf/arm3.urdf
root: base
tip: tip
skill: arm3_min_norm
