# dual_xarm7_impact.yaml -- the impact task in 3-D with two UFACTORY xArm7
# arms on a fixed base: one welds the box, one holds it through a pivot, and
# the box is pushed into a wall.
#
# Tests: spatial_urdf_impact.yaml's weld and pivot with real 7-joint arms. The
# xArm7s (read from example-robot-data's URDF: pip install 'micbench[robots]';
# torque limits 50, 50, 30, 30, 30, 20, 20 N m, the URDF's) stand on a fixed
# plate facing +x (their base z axes along +x), 0.35 m either side of its x
# axis, in microgravity. Arm 1's flange (link_eef) welds a 3 kg,
# 0.2 x 0.5 x 0.2 m box at the centre of its +y face; arm 2's holds the -y
# face through a pivot (a spherical joint: force only), so the grasp matrix
# has 6 + 3 columns and the box's rotation about y rests on arm 1's wrist
# alone. Each tool's z axis points into its face at t = 0. q0 is left out:
# micbench solves the angles that close both grasps (micbench pose prints
# them), each arm nearest its posture (elbow and wrist bent). Each xArm7 has
# one joint more than its end-effector controls (the weld's six coordinates;
# the pivot's position and, as in spatial_urdf_impact.yaml, its orientation
# relative to the box): IC, OIC and MIC act through the dynamically consistent
# inverse of J_C with the posture held in its null space
# (docs/control-laws.md, "Redundant arms"). The box is carried along
# x_des = 1.2 - 0.2 exp(-t) into a wall (a plane at x = 1.2 m facing -x,
# 1e5 N/m at each of two contact points, undamped); its front face, 0.1 m
# ahead of its CM, touches it when x_G = 1.1 m (the desired motion gets there
# at t = ln 2 = 0.69 s).
#
# Expected (measured on this file): contact at t = 0.747 s under MIC and OIC,
# 0.751 s under IC, at 0.097 m/s, peaking at 137 N (IC 178 N); the box
# rebounds twice under MIC (back at 0.81 and 0.85 s), once under OIC (0.80 s),
# not under IC. In steady contact the impedance leaves e_x = 0.1 m: MIC and
# OIC follow f_cx = -(10 + 38 exp(-t)) N (-K_p e_x plus the decaying desired
# motion, -(K_d - M_d - K_p) 0.2 exp(-t)) to 0.01 N from t = 1.5 s, -11.9 N at
# 3 s; IC twice that, -(20 + 76 exp(-t)) N within 0.7 N from t = 1.5 s,
# -23.8 N at 3 s. IC lets the box turn (peak orientation error 0.086 rad, RMS
# 0.034), MIC and OIC hold it to 3e-4 and 5e-4 rad. Nothing saturates under
# any of the three (at most 20 N m of 30 at a joint 4, under IC). Linearised
# at the end IC and MIC are stable (spectral radius 0.9997), OIC marginal
# (1.00002: the pivot's arm's wrist, joints 6 and 7, which OIC leaves without
# end-effector feedback, as in spatial_urdf_impact.yaml).
#
# Why the 2 ms difference (the other files' Eq. 14a spans 10 ms). With 10 ms
# MIC and OIC are unstable here (spectral radius 1.050 at t = 0.2 s, a
# 414 rad/s mode in arm 1's joint 7), and joint 7 saturated 40 % of the run,
# from t = 0.19 s, in free motion. That joint turns the box about y, whose
# 0.02 kg m^2 there are a fiftieth of M_d's 1 kg m^2 and 140 times the wrist's
# own (1.4e-4 kg m^2 about joint 7), so the object level returns the contact
# estimate's error to the command with a gain near 1; a 10 ms difference lags
# the acceleration by 5 ms, 2.07 rad at 414 rad/s, where its error is 1.26
# times the acceleration. Over 2 ms the lag there is 0.41 rad and the error
# 0.41 times the acceleration: the loop is stable (spectral radius 0.99987 at
# t = 0.2 s).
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

estimator:                         # Eq. 13 with Eq. 14a (rates), over two control periods: header
  type: finite_difference
  formula: velocity_difference
  dt: 0.002

simulation:
  duration: 3.0
  control_rate: 1000.0
  integrator: rk4
  step: 0.001
  baumgarte_frequency: 50.0
  divergence_speed: 1000.0
  divergence_drift: 0.01
