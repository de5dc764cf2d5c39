<?xml version="1.0"?>
<!-- A hand-written test arm: base link below a world link, joint axes in odd directions,
     two parallel axes and a nearly parallel pair (Hayati's beta), a fixed joint inside the
     chain, a continuous joint, a tilted prismatic joint, a tool flange and a probe, and a
     two-finger gripper branch that the import must ignore. -->
<robot name="odd_arm">
  <link name="world"/>
  <joint name="world_to_base" type="fixed">
    <parent link="world"/>
    <child link="base_link"/>
    <origin xyz="0.5 -0.2 0.1" rpy="0.1 0.2 0.3"/>
  </joint>
  <link name="base_link"/>
  <joint name="turn" type="revolute">
    <parent link="base_link"/>
    <child link="shoulder"/>
    <origin xyz="0.01 0.02 0.3" rpy="0 0 0.4"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.5" upper="2.5" effort="10" velocity="1"/>
  </joint>
  <link name="shoulder"/>
  <joint name="lift" type="revolute">
    <parent link="shoulder"/>
    <child link="upper_arm"/>
    <origin xyz="0.05 0.1 0.0" rpy="0.3 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.5" upper="1.5" effort="10" velocity="1"/>
  </joint>
  <link name="upper_arm"/>
  <joint name="elbow" type="revolute">
    <parent link="upper_arm"/>
    <child link="forearm"/>
    <origin xyz="0.4 -0.03 0.02" rpy="0 0.7 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.0" upper="2.0" effort="10" velocity="1"/>
  </joint>
  <link name="forearm"/>
  <joint name="elbow_2" type="revolute">
    <parent link="forearm"/>
    <child link="forearm_2"/>
    <origin xyz="0.3 0.01 -0.01" rpy="0.01 0 0.005"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.0" upper="2.0" effort="10" velocity="1"/>
  </joint>
  <link name="forearm_2"/>
  <joint name="forearm_mount" type="fixed">
    <parent link="forearm_2"/>
    <child link="wrist_mount"/>
    <origin xyz="0.05 0 0.02" rpy="0.5 -0.4 1.2"/>
  </joint>
  <link name="wrist_mount"/>
  <joint name="roll" type="continuous">
    <parent link="wrist_mount"/>
    <child link="wrist_1"/>
    <origin xyz="0.02 0.03 0.04" rpy="0 0 0"/>
    <axis xyz="1 1 0"/>
  </joint>
  <link name="wrist_1"/>
  <joint name="slide" type="prismatic">
    <parent link="wrist_1"/>
    <child link="wrist_2"/>
    <origin xyz="0.06 0 0" rpy="0 0.2 0"/>
    <axis xyz="0.3 -0.4 0.866"/>
    <limit lower="-0.05" upper="0.12" effort="10" velocity="1"/>
  </joint>
  <link name="wrist_2"/>
  <joint name="flip" type="revolute">
    <parent link="wrist_2"/>
    <child link="flange"/>
    <origin xyz="0 0.02 0.08" rpy="-0.3 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-3.0" upper="3.0" effort="10" velocity="1"/>
  </joint>
  <link name="flange"/>
  <joint name="flange_to_tool" type="fixed">
    <parent link="flange"/>
    <child link="tool0"/>
    <origin xyz="0.01 0 0.03" rpy="0 1.5707963267948966 0"/>
  </joint>
  <link name="tool0"/>
  <joint name="probe_mount" type="fixed">
    <parent link="tool0"/>
    <child link="probe"/>
    <origin xyz="0.004 -0.003 0.12" rpy="0.2 -0.1 0"/>
  </joint>
  <link name="probe"/>
  <joint name="finger_left" type="prismatic">
    <parent link="tool0"/>
    <child link="left_finger"/>
    <origin xyz="0 0.02 0.05"/>
    <axis xyz="0 1 0"/>
    <limit lower="0" upper="0.04" effort="10" velocity="1"/>
  </joint>
  <link name="left_finger"/>
  <joint name="finger_right" type="prismatic">
    <parent link="tool0"/>
    <child link="right_finger"/>
    <origin xyz="0 -0.02 0.05"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0" upper="0.04" effort="10" velocity="1"/>
  </joint>
  <link name="right_finger"/>
</robot>
