# spatial_impact.yaml -- the paper's experiment in 3-D: two 6-DOF arms on a
# free-flying base push an object into a wall.
#
# The planar impact.yaml, lifted: two arms (DH parameters below, the same arm
# as robots/six_dof_arm.urdf) hold a 3 kg box rigidly at its two ends and
# carry it along x_des = 1.5 - 0.2 exp(-t) into a wall (a plane at x = 1.5 m
# facing -x). The box's front face (two contact points, 0.1 m ahead of its
# CM) touches the wall when x_G = 1.4 m, at t = ln 2 = 0.69 s; in steady
# contact the impedance leaves e_x = 0.1 m and the wall carries
# -K_p e_x = -10 N. The base is free-flying: its thrusters hold its pose with
# the same impedance (MIC's base block).
space: spatial
name: spatial_impact
description: "3-D: two 6-DOF arms on a free-flying base, rigid grasps, a box pushed into a wall; the planar Fig. 4 task in space"
seed: 0
gravity: [0.0, 0.0, 0.0]           # microgravity

base:
  mode: free_flying
  mass: 500.0
  inertia: [80.0, 80.0, 80.0]      # principal moments about the base CM
  pose: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  velocity: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  force_limit: 200.0               # N per axis
  torque_limit: 100.0              # N m per axis

arms:                              # joint 1 axes along +z, 0.35 m either side of the base's x axis
  - name: arm1
    mount: [0.5, 0.35, 0.0, 0.0, 0.0, 0.0]
    q0: [-0.14601225771127527, 0.39935440323946836, -0.1522542283231055, -0.15051844505165818, -0.2444168652711076, -3.104907488367464]
    dh: &six_dof_arm               # a, alpha, d, theta0 (DH, standard); com and principal inertia in joint i's frame
      - {a: 0.0, alpha: 1.5707963267948966, d: 0.3, theta0: 0.0, mass: 8.0, com: [0.0, 0.0, 0.15], inertia: [0.073, 0.073, 0.026], torque_limit: 200.0}
      - {a: 0.6, alpha: 0.0, d: 0.0, theta0: 0.0, mass: 6.0, com: [0.3, 0.0, 0.0], inertia: [0.011, 0.185, 0.185], torque_limit: 200.0}
      - {a: 0.0, alpha: 1.5707963267948966, d: 0.0, theta0: 0.0, mass: 4.0, com: [0.0, -0.1, 0.0], inertia: [0.017, 0.0072, 0.017], torque_limit: 120.0}
      - {a: 0.0, alpha: -1.5707963267948966, d: 0.55, theta0: 0.0, mass: 3.0, com: [0.0, 0.0, 0.3], inertia: [0.042, 0.042, 0.0038], torque_limit: 60.0}
      - {a: 0.0, alpha: 1.5707963267948966, d: 0.0, theta0: 1.5707963267948966, mass: 1.5, com: [0.0, -0.04, 0.0], inertia: [0.0022, 0.0019, 0.0022], torque_limit: 60.0}
      - {a: 0.0, alpha: 0.0, d: 0.12, theta0: 0.0, mass: 0.5, com: [0.0, 0.0, 0.06], inertia: [0.0008, 0.0008, 0.0004], torque_limit: 30.0}
  - name: arm2
    mount: [0.5, -0.35, 0.0, 0.0, 0.0, 0.0]
    q0: [0.14601225771127546, 0.39935440323946836, -0.15225422832310542, 0.1505184450516583, -0.24441686527110768, 3.104907488367464]
    dh: *six_dof_arm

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
  - {arm: 2, point: 2, type: rigid}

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
  orientation: euler               # the paper's Euler angles (Eq. 10)

estimator:                         # Eq. 13 with Eq. 14b
  type: finite_difference
  formula: second_difference
  dt: 0.010

simulation:
  duration: 5.0
  control_rate: 1000.0
  integrator: rk4
  step: 0.001
  baumgarte_frequency: 50.0
  divergence_speed: 1000.0
  divergence_drift: 0.01
