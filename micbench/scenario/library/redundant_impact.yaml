# redundant_impact.yaml -- the paper's experiment with arms that have a joint to spare.
#
# Tests: the impact of impact.yaml (docs/paper-scenario.md) with each arm's
# second link (1 m) split in two halves, straight at t = 0: the same
# end-effector positions, three joints per arm. The grasps are the paper's
# (a pivot and an RCC, force only) and leave the wrist to the posture
# (grasps.i.wrist: posture), so each end-effector controls x and y with three
# joints: one joint more than its grasp controls. IC, OIC and MIC act through
# the dynamically consistent inverse of J_C, with the initial joints held as
# a posture in its null space (docs/control-laws.md, "Redundant arms").
# Expected: the paper's behaviour (contact near t ~ 1.09 s, e_x settling at
# 0.1 m, f_cx at -10 N under MIC and OIC, -20 N under IC), torques saturating
# about as often as the 2-link arms' (1 %), the wrists settling where the
# posture torque holds them nearest the initial joints (arm 2's turns 2.2 rad).
name: redundant_impact
description: "Paper Fig. 4 with 3-link arms: one joint more than the pivot and RCC control, the posture held in the null space"
seed: 0
gravity: [0.0, 0.0]                # microgravity

base:
  mode: fixed                      # "position and attitude of the system base is controlled and does not move"
  mass: 500.0                      # unused while fixed
  inertia: 100.0                   # unused while fixed
  pose: [0.0, 0.0, 0.0]            # inertial origin at joint 1 of arm 1

arms:                              # Table 1's first links; the second split in two halves, straight (q3 = 0)
  - name: arm1
    mount: [0.0, 0.0, 0.0]
    q0: [2.7, -2.7, 0.0]
    qd0: [0.0, 0.0, 0.0]
    links:
      - {length: 1.0, com: 0.5, mass: 10.0, inertia: 1.50, torque_limit: 100.0}
      - {length: 0.5, com: 0.25, mass: 3.0, inertia: 0.0625, torque_limit: 100.0}   # 6 kg over 1 m, halved: m l^2 / 12
      - {length: 0.5, com: 0.25, mass: 3.0, inertia: 0.0625, torque_limit: 100.0}
  - name: arm2
    mount: [1.2, 0.0, 0.0]
    q0: [1.0, 2.5, 0.0]
    qd0: [0.0, 0.0, 0.0]
    links:
      - {length: 1.0, com: 0.5, mass: 10.0, inertia: 1.50, torque_limit: 100.0}
      - {length: 0.5, com: 0.25, mass: 4.0, inertia: 0.0833, torque_limit: 100.0}   # 8 kg over 1 m, halved
      - {length: 0.5, com: 0.25, mass: 4.0, inertia: 0.0833, torque_limit: 100.0}

object:
  mass: 3.0
  inertia: 0.5
  grasp_points: [[-0.3, 0.0], [0.3, 0.0]]   # r_e1, r_e2 in the object frame
  initial:
    at_grasp: 1                    # x_G(0) = p_E1(0) - r_e1 = (0.39603, 0.42737) m
    theta: 0.0
    velocity: [0.0, 0.0, 0.0]

grasps:
  - {arm: 1, point: 1, type: pivot, wrist: posture}      # ideal revolute joint, exact constraint; the wrist: the posture's
  - arm: 2
    point: 2
    type: rcc                                            # Remote Centre Compliance, force only
    wrist: posture                                       # the wrist: the posture's
    stiffness: [2.0e4, 2.0e4]                            # K_e, N/m
    damping: [500.0, 500.0]                              # B_e, N s/m
    rest_offset: initial                                 # d0 = p_E2(0) - p_g2(0) = (0.107918, 0.063308) m: tension-free at t = 0
    compliance_frame: inertial                           # f = K_e (p_E2 - p_g2 - d0) + B_e (v_E2 - v_g2) (docs/paper-scenario.md, Grasps), d0 fixed in the inertial frame

walls:
  - name: wall
    point: [1.2, 0.0]              # x_w = 1.2 m
    normal: [-1.0, 0.0]            # free space is x < 1.2
    stiffness: 1.0e5               # k_w, N/m
    damping: 0.0
    contact_points: [[0.3, 0.0]]   # the object's right end (grasp point 2)

external_wrench: [0.0, 0.0, 0.0]   # F_o = 0

trajectory:                        # x_Gdes = 1 - exp(-t), y_Gdes = 0.5, theta_des = theta(0)
  type: exponential
  start: [0.0, 0.5, 0.0]
  final: [1.0, 0.5, 0.0]
  time_constant: 1.0

impedance:                         # same at the object and at each end-effector
  M_d: [10.0, 10.0, 10.0]          # rotational entry: assumption A1
  K_d: [300.0, 300.0, 300.0]
  K_p: [100.0, 100.0, 100.0]

estimator:                         # Eq. 13 with Eq. 14b
  type: finite_difference
  formula: second_difference
  dt: 0.010

controllers:
  mic:
    W: [1.0, 1.0, 1.0, 1.0]        # grasp-matrix weighting (diagonal), W = I
    F_int: [0.0, 0.0, 0.0, 0.0]    # internal force, F_int = 0

simulation:
  duration: 10.0
  control_rate: 1000.0             # assumption A2: 1 kHz, zero-order hold
  integrator: rk4
  step: 0.001
  baumgarte_frequency: 50.0
  divergence_speed: 1000.0
  divergence_drift: 0.01           # m: an exact grasp violated by more than this is divergence
