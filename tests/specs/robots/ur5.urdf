<?xml version="1.0"?>
<!-- UR5 arm, written for itascc from Universal Robots' published kinematic (DH) and inertial
     parameters (ur_description, ur5.urdf.xacro). Geometry is primitive shapes, no meshes, so the
     same file drives Pinocchio (kinematics for the compiler) and MuJoCo (the plant).
     Angles in radians. -->
<robot name="ur5">
  <mujoco>
    <compiler angle="radian" fusestatic="false" discardvisual="false" balanceinertia="true"/>
  </mujoco>
  <link name="base_link">
    <visual><origin xyz="0 0 0.04"/><geometry><cylinder radius="0.075" length="0.08"/></geometry></visual>
    <collision><origin xyz="0 0 0.04"/><geometry><cylinder radius="0.075" length="0.08"/></geometry></collision>
    <inertial><mass value="4.0"/><origin xyz="0 0 0"/><inertia ixx="0.00443333156" ixy="0" ixz="0" iyy="0.00443333156" iyz="0" izz="0.0072"/></inertial>
  </link>
  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base_link"/><child link="shoulder_link"/>
    <origin xyz="0 0 0.089159" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150" velocity="3.15"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>
  <link name="shoulder_link">
    <visual><geometry><cylinder radius="0.06" length="0.15"/></geometry></visual>
    <collision><geometry><cylinder radius="0.06" length="0.15"/></geometry></collision>
    <inertial><mass value="3.7"/><origin xyz="0 0 0"/><inertia ixx="0.010267495893" ixy="0" ixz="0" iyy="0.010267495893" iyz="0" izz="0.00666"/></inertial>
  </link>
  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_link"/><child link="upper_arm_link"/>
    <origin xyz="0 0.13585 0" rpy="0 1.5707963267948966 0"/><axis xyz="0 1 0"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150" velocity="3.15"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>
  <link name="upper_arm_link">
    <visual><origin xyz="0 0 0.2125"/><geometry><cylinder radius="0.054" length="0.425"/></geometry></visual>
    <collision><origin xyz="0 0 0.2125"/><geometry><cylinder radius="0.054" length="0.425"/></geometry></collision>
    <inertial><mass value="8.393"/><origin xyz="0 0 0.28"/><inertia ixx="0.22689067591" ixy="0" ixz="0" iyy="0.22689067591" iyz="0" izz="0.0151074"/></inertial>
  </link>
  <joint name="elbow_joint" type="revolute">
    <parent link="upper_arm_link"/><child link="forearm_link"/>
    <origin xyz="0 -0.1197 0.425" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="150" velocity="3.15"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>
  <link name="forearm_link">
    <visual><origin xyz="0 0 0.196125"/><geometry><cylinder radius="0.04" length="0.39225"/></geometry></visual>
    <collision><origin xyz="0 0 0.196125"/><geometry><cylinder radius="0.04" length="0.39225"/></geometry></collision>
    <inertial><mass value="2.275"/><origin xyz="0 0 0.25"/><inertia ixx="0.049443313556" ixy="0" ixz="0" iyy="0.049443313556" iyz="0" izz="0.004095"/></inertial>
  </link>
  <joint name="wrist_1_joint" type="revolute">
    <parent link="forearm_link"/><child link="wrist_1_link"/>
    <origin xyz="0 0 0.39225" rpy="0 1.5707963267948966 0"/><axis xyz="0 1 0"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28" velocity="3.2"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>
  <link name="wrist_1_link">
    <visual><origin xyz="0 0.093 0" rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.04" length="0.12"/></geometry></visual>
    <collision><origin xyz="0 0.093 0" rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.04" length="0.12"/></geometry></collision>
    <inertial><mass value="1.219"/><origin xyz="0 0.093 0"/><inertia ixx="0.111172755531" ixy="0" ixz="0" iyy="0.111172755531" iyz="0" izz="0.21942"/></inertial>
  </link>
  <joint name="wrist_2_joint" type="revolute">
    <parent link="wrist_1_link"/><child link="wrist_2_link"/>
    <origin xyz="0 0.093 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28" velocity="3.2"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>
  <link name="wrist_2_link">
    <visual><origin xyz="0 0 0.09465"/><geometry><cylinder radius="0.04" length="0.12"/></geometry></visual>
    <collision><origin xyz="0 0 0.09465"/><geometry><cylinder radius="0.04" length="0.12"/></geometry></collision>
    <inertial><mass value="1.219"/><origin xyz="0 0 0.09465"/><inertia ixx="0.111172755531" ixy="0" ixz="0" iyy="0.111172755531" iyz="0" izz="0.21942"/></inertial>
  </link>
  <joint name="wrist_3_joint" type="revolute">
    <parent link="wrist_2_link"/><child link="wrist_3_link"/>
    <origin xyz="0 0 0.09465" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28" velocity="3.2"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>
  <link name="wrist_3_link">
    <visual><origin xyz="0 0.0723 0" rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.0375" length="0.02"/></geometry></visual>
    <collision><origin xyz="0 0.0723 0" rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.0375" length="0.02"/></geometry></collision>
    <inertial><mass value="0.1879"/><origin xyz="0 0.0823 0"/><inertia ixx="0.0171364731454" ixy="0" ixz="0" iyy="0.0171364731454" iyz="0" izz="0.033822"/></inertial>
  </link>
  <!-- tool0: the flange frame, z out of the flange (ROS-Industrial convention) -->
  <joint name="wrist_3_link-tool0_fixed_joint" type="fixed">
    <parent link="wrist_3_link"/><child link="tool0"/>
    <origin xyz="0 0.0823 0" rpy="-1.5707963267948966 0 0"/>
  </joint>
  <link name="tool0">
    <inertial><mass value="0.001"/><origin xyz="0 0 0"/><inertia ixx="1e-7" ixy="0" ixz="0" iyy="1e-7" iyz="0" izz="1e-7"/></inertial>
  </link>
</robot>
