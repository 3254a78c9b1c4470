<?xml version="1.0"?>
<!-- ptp_arm: a 6-DOF revolute arm with UR5 kinematics (own model, see README.md). -->
<robot name="ptp_arm">
  <link name="base_link">
    <inertial><origin xyz="0 0 0.045"/><mass value="4.0"/><inertia ixx="0.0072" ixy="0" ixz="0" iyy="0.0072" iyz="0" izz="0.0072"/></inertial>
    <visual><origin xyz="0 0 0.045"/><geometry><cylinder radius="0.075" length="0.09"/></geometry><material name="dark"><color rgba="0.25 0.25 0.3 1"/></material></visual>
  </link>
  <link name="shoulder_link">
    <inertial><origin xyz="0 0 0"/><mass value="3.7"/><inertia ixx="0.0102675" ixy="0" ixz="0" iyy="0.00666" iyz="0" izz="0.0102675"/></inertial>
    <visual><origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.06" length="0.15"/></geometry><material name="blue"><color rgba="0.3 0.45 0.75 1"/></material></visual>
  </link>
  <link name="upper_arm_link">
    <inertial><origin xyz="0 0 0.2125"/><mass value="8.393"/><inertia ixx="0.132679" ixy="0" ixz="0" iyy="0.132679" iyz="0" izz="0.0126944"/></inertial>
    <visual><origin xyz="0 0 0.2125" rpy="0 0 0"/><geometry><cylinder radius="0.055" length="0.425"/></geometry><material name="light"><color rgba="0.8 0.8 0.85 1"/></material></visual>
  </link>
  <link name="forearm_link">
    <inertial><origin xyz="0 0 0.196"/><mass value="2.275"/><inertia ixx="0.0302839" ixy="0" ixz="0" iyy="0.0302839" iyz="0" izz="0.00230344"/></inertial>
    <visual><origin xyz="0 0 0.196" rpy="0 0 0"/><geometry><cylinder radius="0.045" length="0.392"/></geometry><material name="light"><color rgba="0.8 0.8 0.85 1"/></material></visual>
  </link>
  <link name="wrist_1_link">
    <inertial><origin xyz="0 0 0"/><mass value="1.219"/><inertia ixx="0.0019504" ixy="0" ixz="0" iyy="0.0009752" iyz="0" izz="0.0019504"/></inertial>
    <visual><origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.04" length="0.12"/></geometry><material name="blue"><color rgba="0.3 0.45 0.75 1"/></material></visual>
  </link>
  <link name="wrist_2_link">
    <inertial><origin xyz="0 0 0"/><mass value="1.219"/><inertia ixx="0.0019504" ixy="0" ixz="0" iyy="0.0019504" iyz="0" izz="0.0009752"/></inertial>
    <visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><cylinder radius="0.04" length="0.12"/></geometry><material name="blue"><color rgba="0.3 0.45 0.75 1"/></material></visual>
  </link>
  <link name="wrist_3_link">
    <inertial><origin xyz="0 0.06 0"/><mass value="0.1879"/><inertia ixx="0.000100213" ixy="0" ixz="0" iyy="0.00015032" iyz="0" izz="0.000100213"/></inertial>
    <visual><origin xyz="0 0.06 0" rpy="1.5707963267948966 0 0"/><geometry><cylinder radius="0.04" length="0.04"/></geometry><material name="blue"><color rgba="0.3 0.45 0.75 1"/></material></visual>
  </link>
  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base_link"/><child link="shoulder_link"/>
    <origin xyz="0 0 0.089159" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.8798" upper="2.8798" velocity="3.1416" effort="150"/>
    <dynamics damping="0.0"/>
  </joint>
  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_link"/><child link="upper_arm_link"/>
    <origin xyz="0 0.13585 0" rpy="0 1.5707963267948966 0"/><axis xyz="0 1 0"/>
    <limit lower="-3.1416" upper="0.0" velocity="3.1416" effort="150"/>
    <dynamics damping="0.0"/>
  </joint>
  <joint name="elbow_joint" type="revolute">
    <parent link="upper_arm_link"/><child link="forearm_link"/>
    <origin xyz="0 -0.1197 0.425" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2.7925" upper="2.7925" velocity="3.1416" effort="150"/>
    <dynamics damping="0.0"/>
  </joint>
  <joint name="wrist_1_joint" type="revolute">
    <parent link="forearm_link"/><child link="wrist_1_link"/>
    <origin xyz="0 0 0.39225" rpy="0 1.5707963267948966 0"/><axis xyz="0 1 0"/>
    <limit lower="-3.1416" upper="3.1416" velocity="3.93" effort="28"/>
    <dynamics damping="0.0"/>
  </joint>
  <joint name="wrist_2_joint" type="revolute">
    <parent link="wrist_1_link"/><child link="wrist_2_link"/>
    <origin xyz="0 0.093 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3.1416" upper="3.1416" velocity="3.93" effort="28"/>
    <dynamics damping="0.0"/>
  </joint>
  <joint name="wrist_3_joint" type="revolute">
    <parent link="wrist_2_link"/><child link="wrist_3_link"/>
    <origin xyz="0 0 0.09465" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-6.2832" upper="6.2832" velocity="3.93" effort="28"/>
    <dynamics damping="0.0"/>
  </joint>
  <!-- Flange (tool0) and the camera frame C: z_C along the tool axis. -->
  <link name="tool0"/>
  <joint name="flange_joint" type="fixed"><parent link="wrist_3_link"/><child link="tool0"/><origin xyz="0 0.0823 0" rpy="-1.5707963267948966 0 0"/></joint>
  <link name="camera_link">
    <visual><origin xyz="0 0 -0.03"/><geometry><box size="0.05 0.05 0.06"/></geometry><material name="black"><color rgba="0.1 0.1 0.1 1"/></material></visual>
    <visual><origin xyz="0 0 0.005"/><geometry><cylinder radius="0.015" length="0.01"/></geometry><material name="lens"><color rgba="0.2 0.2 0.6 1"/></material></visual>
  </link>
  <joint name="camera_joint" type="fixed"><parent link="tool0"/><child link="camera_link"/><origin xyz="0 0 0.06" rpy="0 0 0"/></joint>
  <!-- One torque actuator per joint (effort limits from the joint <limit>). -->
  <transmission type="SimpleTransmission" name="shoulder_pan_joint_trans"><actuator name="shoulder_pan_joint_motor"/><joint name="shoulder_pan_joint"/><mechanicalReduction>1</mechanicalReduction></transmission>
  <transmission type="SimpleTransmission" name="shoulder_lift_joint_trans"><actuator name="shoulder_lift_joint_motor"/><joint name="shoulder_lift_joint"/><mechanicalReduction>1</mechanicalReduction></transmission>
  <transmission type="SimpleTransmission" name="elbow_joint_trans"><actuator name="elbow_joint_motor"/><joint name="elbow_joint"/><mechanicalReduction>1</mechanicalReduction></transmission>
  <transmission type="SimpleTransmission" name="wrist_1_joint_trans"><actuator name="wrist_1_joint_motor"/><joint name="wrist_1_joint"/><mechanicalReduction>1</mechanicalReduction></transmission>
  <transmission type="SimpleTransmission" name="wrist_2_joint_trans"><actuator name="wrist_2_joint_motor"/><joint name="wrist_2_joint"/><mechanicalReduction>1</mechanicalReduction></transmission>
  <transmission type="SimpleTransmission" name="wrist_3_joint_trans"><actuator name="wrist_3_joint_motor"/><joint name="wrist_3_joint"/><mechanicalReduction>1</mechanicalReduction></transmission>
</robot>
