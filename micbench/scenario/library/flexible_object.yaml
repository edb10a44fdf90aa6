# flexible_object.yaml -- the paper's impact with a flexible object.
#
# Tests: the paper's claim that "the more flexible the object is, the worse
# the performance of the OIC will be", while MIC stays smooth. The object is
# two rigid halves (1.5 kg, 0.21625 kg m^2 each, CMs at -/+0.15 m) joined at
# its centre by a planar bushing (axial and lateral 2e4 N/m, bending
# 500 N m/rad, light damping); each grasp is on its own half. The composite
# body is the paper's (3 kg, 0.5 kg m^2), which is what the controllers model;
# they measure the composite CM and the angle of the line through the grasp
# points, as a marker-tracking camera would. Predicts: OIC, with no
# end-effector feedback and Fc_hat carrying the halves' relative motion back
# through M M_d^-1, excites and tracks worse than MIC; the 1-D analysis of
# docs/control-laws.md is stable for OIC while M_d (10 kg) exceeds the far mass.
name: flexible_object
description: "Impact with a flexible object: two halves joined by a bushing"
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
  flexible:
    segments:
      - {mass: 1.5, inertia: 0.21625, com: [-0.15, 0.0]}
      - {mass: 1.5, inertia: 0.21625, com: [0.15, 0.0]}
    bushings:
      - point: [0.0, 0.0]
        stiffness: [2.0e4, 2.0e4, 500.0]   # axial N/m, lateral N/m, bending N m/rad
        damping: [5.0, 5.0, 0.5]           # N s/m, N s/m, N m s/rad
    grasp_segments: [1, 2]                 # grasp 1 on the left half, grasp 2 on the right
    measured_pose: composite               # composite CM + angle of the grasp line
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
