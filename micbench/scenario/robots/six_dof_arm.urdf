<?xml version="1.0"?>
<!-- A 6-DOF anthropomorphic arm with a spherical wrist: exactly the DH arm of micbench.plant.spatial.add_dh_arm
     (joint i turns about its own z; the next joint's frame is Rz(theta0) Tz(d) Tx(a) Rx(alpha) from joint i's frame
     after its rotation, i.e. origin xyz = (a cos theta0, a sin theta0, d), rpy = (alpha, 0, theta0); after link 6 that
     transform places the end-effector link 'tool'). Centre of mass and principal inertia in joint i's frame.
     theta0 = pi/2 at joint 5 keeps the zero pose off the wrist singularity (z4 parallel to z6 at q5 = -pi/2, +pi/2).

     link  a     alpha  d     theta0 mass  com (m)                   inertia (kg m^2)           torque limit (N m)
       1   0.0   +pi/2  0.3   0.0    8.0   (0, 0, 0.15)             (0.073, 0.073, 0.026)      200
       2   0.6   0      0.0   0.0    6.0   (0.3, 0, 0)              (0.011, 0.185, 0.185)      200
       3   0.0   +pi/2  0.0   0.0    4.0   (0, -0.1, 0)             (0.017, 0.0072, 0.017)     120
       4   0.0   -pi/2  0.55  0.0    3.0   (0, 0, 0.3)              (0.042, 0.042, 0.0038)     60
       5   0.0   +pi/2  0.0   pi/2   1.5   (0, -0.04, 0)            (0.0022, 0.0019, 0.0022)   60
       6   0.0   0      0.12  0.0    0.5   (0, 0, 0.06)             (0.0008, 0.0008, 0.0004)   30
-->
<robot name="six_dof_arm">
  <link name="mount"/>
  <link name="link1">
    <inertial>
      <origin xyz="0.0 0.0 0.15" rpy="0 0 0"/>
      <mass value="8.0"/>
      <inertia ixx="0.073" ixy="0" ixz="0" iyy="0.073" iyz="0" izz="0.026"/>
    </inertial>
  </link>
  <link name="link2">
    <inertial>
      <origin xyz="0.3 0.0 0.0" rpy="0 0 0"/>
      <mass value="6.0"/>
      <inertia ixx="0.011" ixy="0" ixz="0" iyy="0.185" iyz="0" izz="0.185"/>
    </inertial>
  </link>
  <link name="link3">
    <inertial>
      <origin xyz="0.0 -0.1 0.0" rpy="0 0 0"/>
      <mass value="4.0"/>
      <inertia ixx="0.017" ixy="0" ixz="0" iyy="0.0072" iyz="0" izz="0.017"/>
    </inertial>
  </link>
  <link name="link4">
    <inertial>
      <origin xyz="0.0 0.0 0.3" rpy="0 0 0"/>
      <mass value="3.0"/>
      <inertia ixx="0.042" ixy="0" ixz="0" iyy="0.042" iyz="0" izz="0.0038"/>
    </inertial>
  </link>
  <link name="link5">
    <inertial>
      <origin xyz="0.0 -0.04 0.0" rpy="0 0 0"/>
      <mass value="1.5"/>
      <inertia ixx="0.0022" ixy="0" ixz="0" iyy="0.0019" iyz="0" izz="0.0022"/>
    </inertial>
  </link>
  <link name="link6">
    <inertial>
      <origin xyz="0.0 0.0 0.06" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.0008" ixy="0" ixz="0" iyy="0.0008" iyz="0" izz="0.0004"/>
    </inertial>
  </link>
  <link name="tool"/>
  <joint name="joint1" type="revolute">
    <parent link="mount"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="200.0" velocity="10.0" lower="-6.3" upper="6.3"/>
  </joint>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.0 0.0 0.3" rpy="1.5707963267948966 0.0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit effort="200.0" velocity="10.0" lower="-6.3" upper="6.3"/>
  </joint>
  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0.6 0.0 0.0" rpy="0.0 0.0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit effort="120.0" velocity="10.0" lower="-6.3" upper="6.3"/>
  </joint>
  <joint name="joint4" type="revolute">
    <parent link="link3"/>
    <child link="link4"/>
    <origin xyz="0.0 0.0 0.0" rpy="1.5707963267948966 0.0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit effort="60.0" velocity="10.0" lower="-6.3" upper="6.3"/>
  </joint>
  <joint name="joint5" type="revolute">
    <parent link="link4"/>
    <child link="link5"/>
    <origin xyz="0.0 0.0 0.55" rpy="-1.5707963267948966 0.0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit effort="60.0" velocity="10.0" lower="-6.3" upper="6.3"/>
  </joint>
  <joint name="joint6" type="revolute">
    <parent link="link5"/>
    <child link="link6"/>
    <origin xyz="0.0 0.0 0.0" rpy="1.5707963267948966 0.0 1.5707963267948966"/>
    <axis xyz="0 0 1"/>
    <limit effort="30.0" velocity="10.0" lower="-6.3" upper="6.3"/>
  </joint>
  <joint name="tool_fixed" type="fixed">
    <parent link="link6"/>
    <child link="tool"/>
    <origin xyz="0.0 0.0 0.12" rpy="0.0 0.0 0.0"/>
  </joint>
</robot>
