<?xml version="1.0"?>
<!-- Kinova Gen3 7-DoF (spherical wrist), kinematics from Kinova's published
     parameters (see GEN3.md in the design notes). The collision model is this
     project's own: one cylinder per link along the segment between its joint
     origins, sized to enclose the real link (radius 55 mm at the shoulder down
     to 40 mm at the wrist). No visual meshes are shipped. Self-collision pairs
     that are excluded are listed in gen3.srdf beside this file. -->
<robot name="gen3">
  <link name="base_link">
    <collision>
      <origin xyz="0.0 0.0 0.06321500000000001" rpy="-0.0 -0.0 -1.5707963267948966"/>
      <geometry><cylinder radius="0.055" length="0.126430"/></geometry>
    </collision>
  </link>
  <link name="shoulder_link">
    <collision>
      <origin xyz="0.0 0.0026875 -0.06419" rpy="3.141592653589793 -0.0418434541985516 1.5707963267948966"/>
      <geometry><cylinder radius="0.055" length="0.188492"/></geometry>
    </collision>
  </link>
  <link name="half_arm_1_link">
    <collision>
      <origin xyz="0.0 -0.10519 -0.0031875" rpy="3.141592653589793 1.5405032864129138 1.5707963267948966"/>
      <geometry><cylinder radius="0.05" length="0.270477"/></geometry>
    </collision>
  </link>
  <link name="half_arm_2_link">
    <collision>
      <origin xyz="0.0 0.0031875 -0.10519" rpy="3.141592653589793 -0.030293040381984108 1.5707963267948966"/>
      <geometry><cylinder radius="0.05" length="0.270477"/></geometry>
    </collision>
  </link>
  <link name="forearm_link">
    <collision>
      <origin xyz="0.0 -0.104215 -0.0031875" rpy="3.141592653589793 1.5402200508495856 1.5707963267948966"/>
      <geometry><cylinder radius="0.045" length="0.258527"/></geometry>
    </collision>
  </link>
  <link name="spherical_wrist_1_link">
    <collision>
      <origin xyz="0.0 8.7525e-05 -0.05296499999999999" rpy="3.141592653589793 -0.0016525048679260365 1.5707963267948966"/>
      <geometry><cylinder radius="0.04" length="0.145930"/></geometry>
    </collision>
  </link>
  <link name="spherical_wrist_2_link">
    <collision>
      <origin xyz="0.0 -0.05296499999999999 -8.7525e-05" rpy="3.141592653589793 1.5691438219270064 1.5707963267948966"/>
      <geometry><cylinder radius="0.04" length="0.145930"/></geometry>
    </collision>
  </link>
  <link name="bracelet_link">
    <collision>
      <origin xyz="0.0 0.0 -0.0307625" rpy="3.141592653589793 -0.0 1.5707963267948966"/>
      <geometry><cylinder radius="0.04" length="0.061525"/></geometry>
    </collision>
  </link>
  <link name="end_effector_link"/>
  <joint name="joint_1" type="continuous">
    <parent link="base_link"/>
    <child link="shoulder_link"/>
    <origin xyz="0.0 0.0 0.15643" rpy="3.141592653589793 0.0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit effort="39" velocity="1.3963"/>
  </joint>
  <joint name="joint_2" type="revolute">
    <parent link="shoulder_link"/>
    <child link="half_arm_1_link"/>
    <origin xyz="0.0 0.005375 -0.12838" rpy="1.5707963267948966 0.0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.41" upper="2.41" effort="39" velocity="1.3963"/>
  </joint>
  <joint name="joint_3" type="continuous">
    <parent link="half_arm_1_link"/>
    <child link="half_arm_2_link"/>
    <origin xyz="0.0 -0.21038 -0.006375" rpy="-1.5707963267948966 0.0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit effort="39" velocity="1.3963"/>
  </joint>
  <joint name="joint_4" type="revolute">
    <parent link="half_arm_2_link"/>
    <child link="forearm_link"/>
    <origin xyz="0.0 0.006375 -0.21038" rpy="1.5707963267948966 0.0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.66" upper="2.66" effort="39" velocity="1.3963"/>
  </joint>
  <joint name="joint_5" type="continuous">
    <parent link="forearm_link"/>
    <child link="spherical_wrist_1_link"/>
    <origin xyz="0.0 -0.20843 -0.006375" rpy="-1.5707963267948966 0.0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit effort="9" velocity="1.2218"/>
  </joint>
  <joint name="joint_6" type="revolute">
    <parent link="spherical_wrist_1_link"/>
    <child link="spherical_wrist_2_link"/>
    <origin xyz="0.0 0.00017505 -0.10593" rpy="1.5707963267948966 0.0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.23" upper="2.23" effort="9" velocity="1.2218"/>
  </joint>
  <joint name="joint_7" type="continuous">
    <parent link="spherical_wrist_2_link"/>
    <child link="bracelet_link"/>
    <origin xyz="0.0 -0.10593 -0.00017505" rpy="-1.5707963267948966 0.0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit effort="9" velocity="1.2218"/>
  </joint>
  <joint name="end_effector" type="fixed">
    <parent link="bracelet_link"/>
    <child link="end_effector_link"/>
    <origin xyz="0.0 0.0 -0.061525" rpy="3.141592653589793 0.0 0.0"/>
  </joint>
</robot>
