# spatial_urdf_impact.yaml -- the impact task with both arms read from a URDF file.
#
# robots/six_dof_arm.urdf is the DH arm of spatial_impact.yaml written as a
# URDF (tests/test_spatial.py checks they are the same arm). The base is
# fixed. Arm 1 welds the box; arm 2 holds it through a pivot (a spherical
# joint: force only), so the grasp matrix has 6 + 3 columns. The
# controllers' orientation errors use the singularity-free rotation vector,
# and the contact estimate differences the measured rates (Eq. 14a).
space: spatial
name: spatial_urdf_impact
description: "3-D impact with URDF arms on a fixed base: one weld, one pivot, rotation-vector orientation errors"
seed: 0
gravity: [0.0, 0.0, 0.0]           # microgravity

base:
  mode: fixed
  mass: 500.0
  inertia: [80.0, 80.0, 80.0]      # principal moments about the base CM
  pose: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  velocity: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]

arms:                              # joint 1 axes along +z, 0.35 m either side of the base's x axis (torque limits: the URDF's)
  - name: arm1
    mount: [0.5, 0.35, 0.0, 0.0, 0.0, 0.0]
    q0: [-0.14601225771127527, 0.39935440323946836, -0.1522542283231055, -0.15051844505165818, -0.2444168652711076, -3.104907488367464]
    urdf: ../../robots/six_dof_arm.urdf   # relative to this file
    ee_link: tool
  - name: arm2
    mount: [0.5, -0.35, 0.0, 0.0, 0.0, 0.0]
    q0: [0.14601225771127546, 0.39935440323946836, -0.15225422832310542, 0.1505184450516583, -0.24441686527110768, 3.104907488367464]
    urdf: ../../robots/six_dof_arm.urdf
    ee_link: tool

object:                            # a 0.2 x 0.5 x 0.2 m box, 3 kg, held at the centres of its y faces
  mass: 3.0
  inertia: [0.0725, 0.02, 0.0725]  # m (b^2 + c^2) / 12
  grasp_points: [[0.0, 0.25, 0.0], [0.0, -0.25, 0.0]]
  initial:
    at_grasp: 1                    # x_G(0) = p_E1(0) - R r_e1 = (1.3, 0, 0)
    orientation: [0.0, 0.0, 0.0]   # the box's axes along the world's (the tools point along +x)
    velocity: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]

grasps:
  - {arm: 1, point: 1, type: rigid}
  - {arm: 2, point: 2, type: pivot}   # force only; the wrist holds its orientation relative to the box

walls:
  - name: wall
    point: [1.5, 0.0, 0.0]
    normal: [-1.0, 0.0, 0.0]       # free space is x < 1.5
    stiffness: 1.0e5
    damping: 0.0
    contact_points: [[0.1, 0.2, 0.0], [0.1, -0.2, 0.0]]   # the front face's corners (on the grasp plane)

external_wrench: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]

trajectory:                        # (x, y, z, roll, pitch, yaw)
  type: exponential
  start: [1.3, 0.0, 0.0, 0.0, 0.0, 0.0]
  final: [1.5, 0.0, 0.0, 0.0, 0.0, 0.0]
  time_constant: 1.0

impedance:                         # the same at the object, each end-effector and the base
  M_d: [10.0, 10.0, 10.0, 1.0, 1.0, 1.0]
  K_d: [300.0, 300.0, 300.0, 30.0, 30.0, 30.0]
  K_p: [100.0, 100.0, 100.0, 10.0, 10.0, 10.0]
  orientation: rotation_vector     # e = log(R_des R^T): no singularity

estimator:                         # Eq. 13 with Eq. 14a (rates). With Eq. 14b's 10 ms second difference
  type: finite_difference          # this weld + pivot pair is unstable under MIC: a real pole at z = 1.35
  formula: velocity_difference     # (299 1/s) in arm 2's wrist (micbench stability ... --at 0.3 --set
  dt: 0.010                        # estimator.formula=second_difference; tests/test_spatial.py checks it)

simulation:
  duration: 5.0
  control_rate: 1000.0
  integrator: rk4
  step: 0.001
  baumgarte_frequency: 50.0
  divergence_speed: 1000.0
  divergence_drift: 0.01
