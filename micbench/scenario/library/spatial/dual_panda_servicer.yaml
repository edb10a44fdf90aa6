# dual_panda_servicer.yaml -- the impact task in 3-D with real arms: two Franka
# Emika Panda arms on a free-flying servicer push a welded payload against a
# docking face.
#
# Tests: the paper's impact on a servicer of realistic size, with redundant
# arms at their real torque limits. The bus is an 800 kg, 1.5 m cube whose
# thrusters (four 22 N thrusters per direction: 88 N per axis, 33 N m per
# axis) hold its pose: MIC gives it the common impedance (Eq. 18-19), OIC and
# IC a PD hold. The two Pandas (7 joints each, read from example-robot-data's
# URDF: pip install 'micbench[robots]'; torque limits 87 N m on joints 1-4,
# 12 N m on 5-7, the URDF's) stand on the bus's front face, 0.3 m either side
# of its x axis, their base z axes along +x. Their hands weld a 20 kg,
# 0.3 x 0.4 x 0.3 m payload at the centres of its y faces, each tool's
# approach axis into its face; q0 is left out, so micbench solves the angles
# that close both welds at t = 0 (micbench pose prints them), each Panda
# nearest its "ready" posture. Each Panda has one joint more than its weld
# controls (7 for 6): IC, OIC and MIC act through the dynamically consistent
# inverse of J_C with the posture held in its null space
# (docs/control-laws.md, "Redundant arms"). The payload is carried along
# x_des = 1.75 - 0.2 exp(-t) into a docking face (a plane at x = 1.80 m facing
# -x, with an energy absorber: 1e5 N/m and 1e3 N s/m over its four contact
# points); the payload's front face, 0.15 m ahead of its CM, touches it when
# x_G = 1.65 m (the desired motion gets there at t = ln 2 = 0.69 s).
#
# Expected (measured on this file): contact at t = 0.93 s under MIC and OIC,
# 0.96 s under IC, at 0.086 m/s, peaking at 140 N (IC 174 N); MIC's and OIC's
# payload rebounds once (back in contact at 1.08 s), IC's stays. In steady
# contact the impedance leaves e_x = 0.1 m and the face carries -K_p e_x: MIC
# and OIC follow f_cx = -(10 + 32 exp(-t)) N (-K_p e_x plus the decaying
# desired motion, -(K_d - M_d - K_p) 0.2 exp(-t); within 0.03 N of it from
# t = 1.5 s; -10.2 N at 5 s), IC twice that (its two end-effectors push in
# parallel, docs/control-laws.md): -(20 + 64 exp(-t)) N within 0.6 N from
# t = 1.5 s, -20.4 N at 5 s. MIC's base yields to the contact as Eq. 18 asks,
# 8.6 cm by 5 s on its way to -F_c / K_p = 0.1 m; OIC's and IC's hold within
# 40 micrometres. Saturation: MIC's x thrust 7.2 % of the run (start-up
# 0.001-0.006 s, the impact 0.93-1.01 s, and 1.08-1.36 s while the base
# yields: its block asks the 800 kg bus to yield like a 40 kg body,
# m_base / M_d = 20 times the contact force, 2.8 kN at the impact's peak),
# IC's 0.8 % (0.99-1.02 s), OIC's none; no Panda joint saturates (at most
# 18 N m of 87 and 9 N m of 12). Linearised at the end all three are stable
# (spectral radius 0.9997).
#
# Why these numbers. M_d = 40 kg (four times the paper's) for a 20 kg payload:
# MIC and OIC feed the contact estimate's error back through the object level,
# and at the Nyquist frequency, where Eq. 14a's 10 ms difference sees nothing
# (docs/control-laws.md, Caution 1), their sampled loop here is unstable above
# a payload of about 71 kg with M_d = 40 kg, and above about 14 kg with
# M_d = 10 kg: with 10 kg and a 20 kg payload this file saturated MIC's and
# OIC's thrusters and most Panda joints 99 % of the run, in free motion from
# the first milliseconds (commands alternating sign every sample; spectral
# radius 1.50 at t = 0). The absorber: an undamped face (1e5 N/m per point)
# threw a 20 kg payload held with M_d = 20 kg back at least ten times in 1.1 s
# (305 N the first time), and MIC's base block multiplies every contact force
# by m_base / M_d (its x thrust saturated 44 % of a 3 s run; OIC's payload was
# off the face at the end). The thrusters: with 200 N and 100 N m, MIC's x
# thrust saturates 2.7 % of the run.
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
  force_limit: 88.0                # N per axis: four 22 N thrusters
  torque_limit: 33.0               # N m per axis: a couple of 22 N thrusters 1.5 m apart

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
    stiffness: 2.5e4               # N/m at each contact point: 1e5 N/m for the four
    damping: 250.0                 # N s/m at each (never pulls): 1e3 N s/m for the four
    contact_points: [[0.15, 0.15, 0.1], [0.15, -0.15, 0.1], [0.15, 0.15, -0.1], [0.15, -0.15, -0.1]]

external_wrench: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]

trajectory:                        # (x, y, z, roll, pitch, yaw)
  type: exponential
  start: [1.55, 0.0, 0.0, 0.0, 0.0, 0.0]
  final: [1.75, 0.0, 0.0, 0.0, 0.0, 0.0]
  time_constant: 1.0

impedance:                         # the same at the payload, each end-effector and the base
  M_d: [40.0, 40.0, 40.0, 1.0, 1.0, 1.0]   # twice the payload: header
  K_d: [300.0, 300.0, 300.0, 30.0, 30.0, 30.0]
  K_p: [100.0, 100.0, 100.0, 10.0, 10.0, 10.0]
  orientation: rotation_vector     # e = log(R_des R^T): no singularity

estimator:                         # Eq. 13 with Eq. 14a (rates)
  type: finite_difference
  formula: velocity_difference
  dt: 0.010

simulation:
  duration: 5.0
  control_rate: 1000.0
  integrator: rk4
  step: 0.001
  baumgarte_frequency: 50.0
  divergence_speed: 1000.0
  divergence_drift: 0.01
