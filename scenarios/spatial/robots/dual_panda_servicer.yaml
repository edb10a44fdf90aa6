# dual_panda_servicer.yaml -- the impact task in 3-D with real arms: two Franka
# Emika Panda arms on a free-flying servicer bus push a welded payload against
# a docking face.
#
# The bus is an 800 kg, 1.5 m cube (its thrusters hold its pose: MIC's base
# block). The two Pandas (7 joints each, read from example-robot-data's URDF:
# pip install 'micbench[robots]') stand on the bus's front face, 0.3 m either
# side of its x axis, their base z axes along +x. Their hands weld a 20 kg,
# 0.3 x 0.4 x 0.3 m payload at the centres of its y faces, each tool's
# approach axis pointing into its face; q0 is left out, so micbench solves
# the angles that close both welds at t = 0 (micbench pose prints them), each
# Panda nearest its "ready" posture. The payload is carried along
# x_des = 1.75 - 0.2 exp(-t) into a docking face (a plane at x = 1.80 m
# facing -x); its front face (four contact points, 0.15 m ahead of its CM)
# touches it when x_G = 1.65 m, at t = ln 2 = 0.69 s, and in steady contact the
# impedance leaves e_x = 0.1 m: the face carries -K_p e_x = -10 N.
#
# Each Panda has one joint more than its weld controls (7 for 6): the
# Jacobian-transpose plug-in runs it (examples.jt_pd_example:JacobianTransposePD);
# IC, OIC and MIC need the redundant task-space law (issue 23, items 1-2).
space: spatial
name: dual_panda_servicer
description: "3-D impact with two Franka Panda arms (7 joints) on a free-flying 800 kg servicer, a welded 20 kg payload pushed against a docking face"
seed: 0
gravity: [0.0, 0.0, 0.0]           # microgravity

base:
  mode: free_flying
  mass: 800.0
  inertia: [300.0, 300.0, 300.0]   # a 1.5 m cube: m (a^2 + b^2) / 12
  pose: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  velocity: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  force_limit: 200.0               # N per axis
  torque_limit: 100.0              # N m per axis

arms:                              # on the front face (x = 0.75 m), base z along +x (pitch +90 deg); torque limits: the URDF's
  - name: left
    robot: panda                   # end-effector: panda_hand_tcp, between the fingertips
    mount: [0.75, 0.3, 0.0, 0.0, 1.5707963267948966, 0.0]
  - name: right
    robot: panda
    mount: [0.75, -0.3, 0.0, 0.0, 1.5707963267948966, 0.0]

object:                            # the payload: 0.3 x 0.4 x 0.3 m, 20 kg, held at the centres of its y faces
  mass: 20.0
  inertia: [0.4167, 0.3, 0.4167]   # m (b^2 + c^2) / 12
  grasp_points: [[0.0, 0.2, 0.0], [0.0, -0.2, 0.0]]
  initial:
    pose: [1.55, 0.0, 0.0, 0.0, 0.0, 0.0]
    velocity: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]

grasps:                            # each tool's z (approach) axis into its face, its x along the payload's x
  - {arm: 1, point: 1, type: rigid, orientation: [1.5707963267948966, 0.0, 0.0]}
  - {arm: 2, point: 2, type: rigid, orientation: [-1.5707963267948966, 0.0, 0.0]}

walls:
  - name: docking_face
    point: [1.8, 0.0, 0.0]
    normal: [-1.0, 0.0, 0.0]       # free space is x < 1.8
    stiffness: 1.0e5
    damping: 0.0
    contact_points: [[0.15, 0.15, 0.1], [0.15, -0.15, 0.1], [0.15, 0.15, -0.1], [0.15, -0.15, -0.1]]

external_wrench: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]

trajectory:                        # (x, y, z, roll, pitch, yaw)
  type: exponential
  start: [1.55, 0.0, 0.0, 0.0, 0.0, 0.0]
  final: [1.75, 0.0, 0.0, 0.0, 0.0, 0.0]
  time_constant: 1.0

impedance:                         # the same at the payload, each end-effector and the base
  M_d: [10.0, 10.0, 10.0, 1.0, 1.0, 1.0]
  K_d: [300.0, 300.0, 300.0, 30.0, 30.0, 30.0]
  K_p: [100.0, 100.0, 100.0, 10.0, 10.0, 10.0]
  orientation: rotation_vector     # e = log(R_des R^T): no singularity

estimator:                         # Eq. 13 with Eq. 14a (rates)
  type: finite_difference
  formula: velocity_difference
  dt: 0.010

simulation:
  duration: 3.0
  control_rate: 1000.0
  integrator: rk4
  step: 0.001
  baumgarte_frequency: 50.0
  divergence_speed: 1000.0
  divergence_drift: 0.01
