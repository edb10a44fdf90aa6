# dual_ur5_free_floating.yaml -- two Universal Robots UR5 arms on a
# free-floating base carry a welded box through a motion in all six
# coordinates (no thrusters, no wall).
#
# Tests: spatial_free_motion.yaml with real 6-joint arms. The base is a
# 600 kg, 1.2 m cube left free-floating: the arms' reactions move it and the
# system's momentum is conserved. The UR5s (read from example-robot-data's
# URDF: pip install 'micbench[robots]'; torque limits 150 / 28 N m, the
# URDF's) stand on its front face, 0.45 m either side of its x axis, their
# base z axes along +x turned 0.5 rad outward: so their wrists start 1.3 rad
# from the singularity at q5 = 0 (mounted straight, 0.3 m out, no angles reach
# the grasps: the shoulder offset keeps the wrist from the box; micbench pose
# says by how much). Their flanges (tool0) weld a 5 kg, 0.2 x 0.5 x 0.2 m box
# at the centres of its y faces, each tool's z axis into its face. q0 is left
# out: micbench solves the angles that close both welds at t = 0 (micbench
# pose prints them), from the UR5's home posture. The box is carried 0.1 m and
# 0.1-0.15 rad in each coordinate with a time constant of 0.5 s, as in
# spatial_free_motion.yaml. Each UR5 has one joint per weld coordinate, so J_C
# is square (12 joints for two 6-D end-effectors, through the generalised
# Jacobian): the laws are the paper's, with no null space.
#
# Expected (measured on this file): the error of a body at its target
# impedance obeys M_d edd + K_d ed + K_p e = 0 from e = 0 and ed = x_des'(0),
# the trajectory's initial rate (0.2 m/s and 0.2-0.3 rad/s): e(t) = ed(0)
# (exp(-0.337 t) - exp(-29.66 t)) / 29.33, peaking at 6.4 mm (0.013 rad) at
# t = 0.15 s and 2.5 mm (0.005 rad) at 3 s. MIC and OIC follow it (6.3 mm and
# 0.0130 rad at the peak, 2.4 mm and 0.0050 rad at 3 s), IC a little less well
# (RMS position error 7.9 mm against 7.4-7.5 mm, impedance residual at the box
# 1.6 N against 0.6 N: it does not model the box). MIC's and OIC's contact
# estimate, whose truth is zero, has an RMS of 1.3 N. The base moves 2-4 mm
# and turns 0.024 rad under all three and nothing saturates (at most 38 N m of
# 150 and 4 N m of 28). Linearised at the end all three are marginal (spectral
# radius 1.000004: a free-floating base's momentum, as
# spatial_free_motion.yaml).
space: spatial
name: dual_ur5_free_floating
description: "3-D free motion: two UR5 arms (6 joints) on a free-floating 600 kg base carry a welded box through all six coordinates"
seed: 0
gravity: [0.0, 0.0, 0.0]           # microgravity

base:
  mode: free_floating
  mass: 600.0
  inertia: [144.0, 144.0, 144.0]   # a 1.2 m cube: m (a^2 + b^2) / 12
  pose: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  velocity: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]

arms:                              # on the front face (x = 0.6 m), base z along +x (pitch +90 deg), turned 0.5 rad outward (yaw)
  - name: left
    robot: ur5                     # end-effector: tool0, the flange
    mount: [0.6, 0.45, 0.0, 0.0, 1.5707963267948966, 0.5]
  - name: right
    robot: ur5
    mount: [0.6, -0.45, 0.0, 0.0, 1.5707963267948966, -0.5]

object:                            # a 0.2 x 0.5 x 0.2 m box, 5 kg, held at the centres of its y faces
  mass: 5.0
  inertia: [0.1208, 0.0333, 0.1208]   # m (b^2 + c^2) / 12
  grasp_points: [[0.0, 0.25, 0.0], [0.0, -0.25, 0.0]]
  initial:
    pose: [1.2, 0.0, 0.0, 0.0, 0.0, 0.0]
    velocity: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]

grasps:                            # each flange's z axis into its face, its x along the box's x
  - {arm: 1, point: 1, type: rigid, orientation: [1.5707963267948966, 0.0, 0.0]}
  - {arm: 2, point: 2, type: rigid, orientation: [-1.5707963267948966, 0.0, 0.0]}

external_wrench: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]

trajectory:                        # (x, y, z, roll, pitch, yaw)
  type: exponential
  start: [1.2, 0.0, 0.0, 0.0, 0.0, 0.0]
  final: [1.3, 0.1, -0.1, 0.1, -0.1, 0.15]
  time_constant: 0.5

impedance:                         # the same at the box and each end-effector
  M_d: [10.0, 10.0, 10.0, 1.0, 1.0, 1.0]
  K_d: [300.0, 300.0, 300.0, 30.0, 30.0, 30.0]
  K_p: [100.0, 100.0, 100.0, 10.0, 10.0, 10.0]
  orientation: rotation_vector     # e = log(R_des R^T): no singularity

estimator:                         # no contact: the estimate should stay near zero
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
