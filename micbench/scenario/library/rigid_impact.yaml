# rigid_impact.yaml -- the paper's task with rigid grasps: two 3-link arms weld
# themselves to the object's ends and push it into a wall.
#
# Tests: the multiple impedance property (Eq. 22). With rigid grasps every
# end-effector's angle is the object's plus a constant, and the wall's contact
# point lies on the object's x axis through its CM, so at theta = 0 the contact
# has no moment: the object's and each end-effector's impedance are then
# consistent, and MIC with the exact contact force and no saturation should
# make M_d edd + K_d ed + K_p e + F_c = 0 hold at the object and at each
# end-effector. IC enforces it at the end-effectors only (the object's
# inertia acts as a disturbance, and the wall sees both arms' stiffness in
# parallel); OIC at the object only.
# The wall line x = 1.2 m passes through arm 2's mount: only the listed object
# point can touch it (a planar abstraction).
name: rigid_impact
description: "Paper's task with rigid grasps on two 3-link arms: the Eq. 22 property"
seed: 0
gravity: [0.0, 0.0]

base:
  mode: fixed
  mass: 500.0
  inertia: 100.0
  pose: [0.0, 0.0, 0.0]

arms:
  - name: arm1                     # wrist at (0, 0.5), end-effector at (0.3, 0.5) pointing +x
    mount: [0.0, 0.0, 0.0]
    q0: [2.617993877991494, -2.0943951023931953, -0.5235987755982988]   # 5 pi/6, -2 pi/3, -pi/6
    qd0: [0.0, 0.0, 0.0]
    links:
      - {length: 0.5, com: 0.25, mass: 8.0, inertia: 0.60, torque_limit: 150.0}
      - {length: 0.5, com: 0.25, mass: 5.0, inertia: 0.40, torque_limit: 150.0}
      - {length: 0.3, com: 0.15, mass: 2.0, inertia: 0.05, torque_limit: 50.0}
  - name: arm2                     # wrist at (1.2, 0.5), end-effector at (0.9, 0.5) pointing -x
    mount: [1.2, 0.0, 0.0]
    q0: [0.5235987755982988, 2.0943951023931953, 0.5235987755982988]    # pi/6, 2 pi/3, pi/6
    qd0: [0.0, 0.0, 0.0]
    links:
      - {length: 0.5, com: 0.25, mass: 8.0, inertia: 0.60, torque_limit: 150.0}
      - {length: 0.5, com: 0.25, mass: 5.0, inertia: 0.40, torque_limit: 150.0}
      - {length: 0.3, com: 0.15, mass: 2.0, inertia: 0.05, torque_limit: 50.0}

object:
  mass: 3.0
  inertia: 0.5
  grasp_points: [[-0.3, 0.0], [0.3, 0.0]]
  initial:
    at_grasp: 1                    # x_G(0) = (0.6, 0.5); grasp 2 then closes at arm 2's end-effector too
    theta: 0.0
    velocity: [0.0, 0.0, 0.0]

grasps:
  - {arm: 1, point: 1, type: rigid}
  - {arm: 2, point: 2, type: rigid}

walls:
  - name: wall
    point: [1.2, 0.0]
    normal: [-1.0, 0.0]
    stiffness: 1.0e5
    damping: 0.0
    contact_points: [[0.3, 0.0]]   # on the object's x axis: no moment at theta = 0

external_wrench: [0.0, 0.0, 0.0]

trajectory:                        # x_Gdes = 1 - 0.4 exp(-t): blocked at x_G = 0.9, so e_x -> 0.1 m
  type: exponential
  start: [0.6, 0.5, 0.0]
  final: [1.0, 0.5, 0.0]
  time_constant: 1.0

impedance:
  M_d: [10.0, 10.0, 10.0]
  K_d: [300.0, 300.0, 300.0]
  K_p: [100.0, 100.0, 100.0]

estimator:
  type: finite_difference
  formula: second_difference
  dt: 0.010

simulation:
  duration: 10.0
  control_rate: 1000.0
  integrator: rk4
  step: 0.001
  baumgarte_frequency: 50.0
  divergence_speed: 1000.0
  divergence_drift: 0.01           # m: an exact grasp violated by more than this is divergence
