# dual_xarm7_impact.yaml -- the impact task in 3-D with two UFACTORY xArm7
# arms on a fixed base (a ground testbed): one welds the box, one holds it
# through a pivot, and the box is pushed into a wall.
#
# The xArm7s (7 joints each, read from example-robot-data's URDF: pip install
# 'micbench[robots]'; torque limits 50 / 30 / 20 N m, the URDF's) stand on a
# fixed plate facing +x (their base z axes along +x), 0.35 m either side of
# its x axis. Arm 1's flange (link_eef) welds a 3 kg, 0.2 x 0.5 x 0.2 m box at
# the centre of its +y face; arm 2's holds the -y face through a pivot (a
# spherical joint: force only), as in spatial_urdf_impact.yaml, so the grasp
# matrix has 6 + 3 columns. Each tool's z axis points into its face at t = 0.
# q0 is left out: micbench solves the angles that close both grasps (micbench
# pose prints them), each arm nearest its posture (elbow and wrist bent).
# The box is carried along x_des = 1.2 - 0.2 exp(-t) into a wall (a plane at
# x = 1.2 m facing -x); its front face (two contact points, 0.1 m ahead of its
# CM) touches it when x_G = 1.1 m, at t = ln 2 = 0.69 s, and in steady contact
# the impedance leaves e_x = 0.1 m: the wall carries -K_p e_x = -10 N.
#
# An xArm7 has one joint more than a weld controls and four more than a
# pivot: the Jacobian-transpose plug-in runs it
# (examples.jt_pd_example:JacobianTransposePD); IC, OIC and MIC need the
# redundant task-space law (issue 23, items 1-2).
space: spatial
name: dual_xarm7_impact
description: "3-D impact with two UFACTORY xArm7 arms (7 joints) on a fixed base, one weld and one pivot, a box pushed into a wall"
seed: 0
gravity: [0.0, 0.0, 0.0]           # microgravity

base:
  mode: fixed
  mass: 500.0
  inertia: [80.0, 80.0, 80.0]
  pose: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  velocity: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]

arms:                              # base z along +x (pitch +90 deg); torque limits: the URDF's
  - name: arm1
    robot: xarm7                   # end-effector: link_eef, the flange
    mount: [0.3, 0.35, 0.0, 0.0, 1.5707963267948966, 0.0]
  - name: arm2
    robot: xarm7
    mount: [0.3, -0.35, 0.0, 0.0, 1.5707963267948966, 0.0]

object:                            # a 0.2 x 0.5 x 0.2 m box, 3 kg, held at the centres of its y faces
  mass: 3.0
  inertia: [0.0725, 0.02, 0.0725]  # m (b^2 + c^2) / 12
  grasp_points: [[0.0, 0.25, 0.0], [0.0, -0.25, 0.0]]
  initial:
    pose: [1.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    velocity: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]

grasps:                            # each tool's z axis into its face at t = 0
  - {arm: 1, point: 1, type: rigid, orientation: [1.5707963267948966, 0.0, 0.0]}
  - {arm: 2, point: 2, type: pivot, orientation: [-1.5707963267948966, 0.0, 0.0]}   # force only; the wrist starts there

walls:
  - name: wall
    point: [1.2, 0.0, 0.0]
    normal: [-1.0, 0.0, 0.0]       # free space is x < 1.2
    stiffness: 1.0e5
    damping: 0.0
    contact_points: [[0.1, 0.2, 0.0], [0.1, -0.2, 0.0]]   # the front face's corners (on the grasp plane)

external_wrench: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]

trajectory:                        # (x, y, z, roll, pitch, yaw)
  type: exponential
  start: [1.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  final: [1.2, 0.0, 0.0, 0.0, 0.0, 0.0]
  time_constant: 1.0

impedance:                         # the same at the object and each end-effector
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
