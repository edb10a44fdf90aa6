# free_motion.yaml -- the paper's task without the wall.
#
# Tests: tracking in free motion. The object follows x_Gdes = 1 - exp(-t).
# Predicts (docs/control-laws.md): MIC and OIC compensate the object's inertia
# (their object error obeys the target impedance); IC does not, so its object
# lags by about m xdd_des / (n K_p) while the desired acceleration lasts.
name: free_motion
description: "The paper's task in free motion (no wall): tracking and inertia compensation"
seed: 0
gravity: [0.0, 0.0]                # microgravity

base:
  mode: fixed                      # "position and attitude of the system base is controlled and does not move"
  mass: 500.0                      # unused while fixed
  inertia: 100.0                   # unused while fixed
  pose: [0.0, 0.0, 0.0]            # inertial origin at joint 1 of arm 1

arms:                              # Table 1; q1 from +x, q2 relative to link 1
  - name: arm1
    mount: [0.0, 0.0, 0.0]
    q0: [2.7, -2.7]
    qd0: [0.0, 0.0]
    links:
      - {length: 1.0, com: 0.5, mass: 10.0, inertia: 1.50, torque_limit: 100.0}
      - {length: 1.0, com: 0.5, mass: 6.0, inertia: 0.80, torque_limit: 100.0}
  - name: arm2
    mount: [1.2, 0.0, 0.0]
    q0: [1.0, 2.5]
    qd0: [0.0, 0.0]
    links:
      - {length: 1.0, com: 0.5, mass: 10.0, inertia: 1.50, torque_limit: 100.0}
      - {length: 1.0, com: 0.5, mass: 8.0, inertia: 0.80, torque_limit: 100.0}

object:
  mass: 3.0
  inertia: 0.5
  grasp_points: [[-0.3, 0.0], [0.3, 0.0]]   # r_e1, r_e2 in the object frame
  initial:
    at_grasp: 1                    # x_G(0) = p_E1(0) - r_e1 = (0.39603, 0.42737) m
    theta: 0.0
    velocity: [0.0, 0.0, 0.0]

grasps:
  - {arm: 1, point: 1, type: pivot}                      # ideal revolute joint, exact constraint
  - arm: 2
    point: 2
    type: rcc                                            # Remote Centre Compliance, force only
    stiffness: [2.0e4, 2.0e4]                            # K_e, N/m
    damping: [500.0, 500.0]                              # B_e, N s/m
    rest_offset: initial                                 # d0 = p_E2(0) - p_g2(0) = (0.107918, 0.063308) m: tension-free at t = 0
    compliance_frame: inertial                           # f = K_e (p_E2 - p_g2 - d0) + B_e (v_E2 - v_g2) (docs/paper-scenario.md, Grasps), d0 fixed in the inertial frame

walls: []                         # no obstacle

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
