# NAO legs (§VII), 11 independent joints (RHipYawPitch tied to LHipYawPitch), the URDF shipped by
# the qibullet package (read as a file, qibullet is not imported). Default skill: nao_balance;
# also nao_walk_left, nao_walk_right (the swing phase of steps).
name: nao
urdf: package://qibullet/robot_data/nao.urdf
root: torso
tip: l_sole
joints: [LHipYawPitch, LHipRoll, LHipPitch, LKneePitch, LAnklePitch, LAnkleRoll,
         RHipRoll, RHipPitch, RKneePitch, RAnklePitch, RAnkleRoll]
ties: {RHipYawPitch: LHipYawPitch}
# the other joints: head straight, arms hanging beside the body slightly forward and out, elbows
# a little bent, hands closed (fingers follow LHand/RHand through the URDF's <mimic> tags)
fixed: {HeadYaw: 0.0, HeadPitch: 0.0,
        LShoulderPitch: 1.4, LShoulderRoll: 0.2, LElbowYaw: -1.2, LElbowRoll: -0.5,
        LWristYaw: 0.0, LHand: 0.0,
        RShoulderPitch: 1.4, RShoulderRoll: -0.2, RElbowYaw: 1.2, RElbowRoll: 0.5,
        RWristYaw: 0.0, RHand: 0.0}
skill: nao_balance
# the paper's walking manifolds use d = 4, K = 20 (§VII-A2); the balance manifold's d and K come
# from cross-validation (python -m torchmanifold.experiments.table2 prints them)
model_defaults:
  d: 4
  num_kernels: 20
