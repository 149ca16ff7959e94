<?xml version="1.0"?>
<!-- Schunk PRL 7-DOF arm with the Schunk Dexterous Hand (SDH), written for uagrasp from public
     kinematic numbers (see docs/robot.md). Units: metres, radians. Collision geometry is primitive:
     every <cylinder> below is turned into a capsule of the same radius and segment length by
     robot.model (URDF has no capsule element). No meshes. -->
<robot name="schunk_sdh">
  <link name="world"/>
  <joint name="world_base" type="fixed">
    <parent link="world"/><child link="base"/>
    <origin xyz="0 0 0.25" rpy="0 0 0"/>
  </joint>
  <link name="base">
    <collision><origin xyz="0.0530501025 0.0112336878 0.468474026" rpy="0 0.115238423 0.208673615"/><geometry><cylinder radius="0.066" length="0.943203949"/></geometry></collision>
  </link>
  <link name="m3">
    <inertial><origin xyz="0 0 0"/><mass value="1.0"/><inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 0.0875" rpy="0 0 0"/><geometry><cylinder radius="0.066" length="0.175"/></geometry></collision>
  </link>
  <link name="m4">
    <inertial><origin xyz="0 0 0"/><mass value="1.0"/><inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="-0.0875 0 0" rpy="0 1.57079633 3.14159265"/><geometry><cylinder radius="0.066" length="0.175"/></geometry></collision>
  </link>
  <link name="m5">
    <inertial><origin xyz="0 0 0"/><mass value="1.0"/><inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 0.07575" rpy="0 0 0"/><geometry><cylinder radius="0.056" length="0.1515"/></geometry></collision>
  </link>
  <link name="m6">
    <inertial><origin xyz="0 0 0"/><mass value="1.0"/><inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="-0.07575 0 0" rpy="0 1.57079633 3.14159265"/><geometry><cylinder radius="0.056" length="0.1515"/></geometry></collision>
  </link>
  <link name="m7">
    <inertial><origin xyz="0 0 0"/><mass value="1.0"/><inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 -0.062875" rpy="0 3.14159265 0"/><geometry><cylinder radius="0.045" length="0.12575"/></geometry></collision>
  </link>
  <link name="m8">
    <inertial><origin xyz="0 0 0"/><mass value="1.0"/><inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="-0.062875 0 0" rpy="0 1.57079633 3.14159265"/><geometry><cylinder radius="0.045" length="0.12575"/></geometry></collision>
  </link>
  <link name="m9">
    <inertial><origin xyz="0 0 0"/><mass value="1.0"/><inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 -0.0537" rpy="0 3.14159265 0"/><geometry><cylinder radius="0.0385" length="0.1074"/></geometry></collision>
  </link>
  <joint name="j1" type="revolute">
    <parent link="base"/><child link="m3"/>
    <origin xyz="0.106100205 0.0224673755 0.936948052" rpy="-1.57079633 1.30899694 2.00712864"/>
    <axis xyz="1 0 0"/>
    <limit lower="-2" upper="2" effort="100" velocity="1"/>
  </joint>
  <joint name="j2" type="revolute">
    <parent link="m3"/><child link="m4"/>
    <origin xyz="0 0 0.175" rpy="-1.83259571 1.57079633 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-2" upper="2" effort="100" velocity="1"/>
  </joint>
  <joint name="j3" type="revolute">
    <parent link="m4"/><child link="m5"/>
    <origin xyz="-0.175 0 0" rpy="1.57079633 -1.57079633 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-2" upper="0.2" effort="100" velocity="1"/>
  </joint>
  <joint name="j4" type="revolute">
    <parent link="m5"/><child link="m6"/>
    <origin xyz="0 0 0.1515" rpy="-1.57079633 1.57079633 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-2" upper="2" effort="100" velocity="1"/>
  </joint>
  <joint name="j5" type="revolute">
    <parent link="m6"/><child link="m7"/>
    <origin xyz="-0.1515 0 0" rpy="-1.57079633 -1.57079633 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-2" upper="0.2" effort="100" velocity="1"/>
  </joint>
  <joint name="j6" type="revolute">
    <parent link="m7"/><child link="m8"/>
    <origin xyz="0 0 -0.12575" rpy="-1.57079633 -1.57079633 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-3" upper="3" effort="100" velocity="1"/>
  </joint>
  <joint name="j7" type="revolute">
    <parent link="m8"/><child link="m9"/>
    <origin xyz="-0.12575 0 0" rpy="0 1.57079633 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-2" upper="2" effort="100" velocity="1"/>
  </joint>
  <joint name="hand_mount" type="fixed">
    <parent link="m9"/><child link="sdh_palm"/>
    <origin xyz="0 0 -0.1074" rpy="3.14159265 0 1.57079633"/>
  </joint>
  <link name="sdh_palm">
    <inertial><origin xyz="0 0 0"/><mass value="1.03"/><inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="-0.0095 0 0.0355" rpy="0 0 0"/><geometry><box size="0.113 0.122 0.077"/></geometry></collision>
  </link>
  <joint name="sdh_f1_knuckle" type="revolute">
    <parent link="sdh_palm"/><child link="sdh_f1_base_link"/>
    <origin xyz="0.01905 0.033 0.0745" rpy="0 0 3.14159265"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="1.57079633" effort="100" velocity="1.396"/>
  </joint>
  <link name="sdh_f1_base_link">
    <inertial><origin xyz="0 0 0"/><mass value="0.047"/><inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="sdh_f1_proximal" type="revolute">
    <parent link="sdh_f1_base_link"/><child link="sdh_f1_proximal_link"/>
    <origin xyz="0 0 0.0165" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.57079633" upper="1.57079633" effort="100" velocity="1.745"/>
  </joint>
  <link name="sdh_f1_proximal_link">
    <inertial><origin xyz="0 0 0"/><mass value="0.167"/><inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 0.04325" rpy="0 0 0"/><geometry><cylinder radius="0.013" length="0.0865"/></geometry></collision>
  </link>
  <joint name="sdh_f1_distal" type="revolute">
    <parent link="sdh_f1_proximal_link"/><child link="sdh_f1_distal_link"/>
    <origin xyz="0 0 0.0865" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.57079633" upper="1.57079633" effort="100" velocity="1.745"/>
  </joint>
  <link name="sdh_f1_distal_link">
    <inertial><origin xyz="0 0 0"/><mass value="0.093"/><inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 0.02775" rpy="0 0 0"/><geometry><cylinder radius="0.013" length="0.0555"/></geometry></collision>
  </link>
  <joint name="f1_tip_marker" type="fixed">
    <parent link="sdh_f1_distal_link"/><child link="f1_tip"/>
    <origin xyz="0.014 0 0.044" rpy="0 1.3962634 0"/>
  </joint>
  <link name="f1_tip">
  </link>
  <joint name="f1_proximal_marker" type="fixed">
    <parent link="sdh_f1_proximal_link"/><child link="f1_proximal_pad"/>
    <origin xyz="0.014 0 0.055" rpy="0 1.57079633 0"/>
  </joint>
  <link name="f1_proximal_pad">
  </link>
  <joint name="sdh_f2_knuckle" type="revolute">
    <parent link="sdh_palm"/><child link="sdh_f2_base_link"/>
    <origin xyz="0.01905 -0.033 0.0745" rpy="0 0 3.14159265"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.57079633" upper="0" effort="100" velocity="1.396"/>
    <mimic joint="sdh_f1_knuckle" multiplier="-1" offset="0"/>
  </joint>
  <link name="sdh_f2_base_link">
    <inertial><origin xyz="0 0 0"/><mass value="0.047"/><inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="sdh_f2_proximal" type="revolute">
    <parent link="sdh_f2_base_link"/><child link="sdh_f2_proximal_link"/>
    <origin xyz="0 0 0.0165" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.57079633" upper="1.57079633" effort="100" velocity="1.745"/>
  </joint>
  <link name="sdh_f2_proximal_link">
    <inertial><origin xyz="0 0 0"/><mass value="0.167"/><inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 0.04325" rpy="0 0 0"/><geometry><cylinder radius="0.013" length="0.0865"/></geometry></collision>
  </link>
  <joint name="sdh_f2_distal" type="revolute">
    <parent link="sdh_f2_proximal_link"/><child link="sdh_f2_distal_link"/>
    <origin xyz="0 0 0.0865" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.57079633" upper="1.57079633" effort="100" velocity="1.745"/>
  </joint>
  <link name="sdh_f2_distal_link">
    <inertial><origin xyz="0 0 0"/><mass value="0.093"/><inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 0.02775" rpy="0 0 0"/><geometry><cylinder radius="0.013" length="0.0555"/></geometry></collision>
  </link>
  <joint name="f2_tip_marker" type="fixed">
    <parent link="sdh_f2_distal_link"/><child link="f2_tip"/>
    <origin xyz="0.014 0 0.044" rpy="0 1.3962634 0"/>
  </joint>
  <link name="f2_tip">
  </link>
  <joint name="f2_proximal_marker" type="fixed">
    <parent link="sdh_f2_proximal_link"/><child link="f2_proximal_pad"/>
    <origin xyz="0.014 0 0.055" rpy="0 1.57079633 0"/>
  </joint>
  <link name="f2_proximal_pad">
  </link>
  <joint name="sdh_thumb_base" type="fixed">
    <parent link="sdh_palm"/><child link="sdh_thumb_base_link"/>
    <origin xyz="-0.03811 0 0.0745" rpy="0 0 0"/>
  </joint>
  <link name="sdh_thumb_base_link">
  </link>
  <joint name="sdh_thumb_proximal" type="revolute">
    <parent link="sdh_thumb_base_link"/><child link="sdh_thumb_proximal_link"/>
    <origin xyz="0 0 0.0165" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.57079633" upper="1.57079633" effort="100" velocity="1.745"/>
  </joint>
  <link name="sdh_thumb_proximal_link">
    <inertial><origin xyz="0 0 0"/><mass value="0.167"/><inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 0.04325" rpy="0 0 0"/><geometry><cylinder radius="0.013" length="0.0865"/></geometry></collision>
  </link>
  <joint name="sdh_thumb_distal" type="revolute">
    <parent link="sdh_thumb_proximal_link"/><child link="sdh_thumb_distal_link"/>
    <origin xyz="0 0 0.0865" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.57079633" upper="1.57079633" effort="100" velocity="1.745"/>
  </joint>
  <link name="sdh_thumb_distal_link">
    <inertial><origin xyz="0 0 0"/><mass value="0.093"/><inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 0.02775" rpy="0 0 0"/><geometry><cylinder radius="0.013" length="0.0555"/></geometry></collision>
  </link>
  <joint name="thumb_tip_marker" type="fixed">
    <parent link="sdh_thumb_distal_link"/><child link="thumb_tip"/>
    <origin xyz="0.014 0 0.044" rpy="0 1.3962634 0"/>
  </joint>
  <link name="thumb_tip">
  </link>
  <joint name="thumb_proximal_marker" type="fixed">
    <parent link="sdh_thumb_proximal_link"/><child link="thumb_proximal_pad"/>
    <origin xyz="0.014 0 0.055" rpy="0 1.57079633 0"/>
  </joint>
  <link name="thumb_proximal_pad">
  </link>
  <joint name="palm_center_marker" type="fixed">
    <parent link="sdh_palm"/><child link="palm_center"/>
    <origin xyz="0 0 0.174" rpy="0 0 0"/>
  </joint>
  <link name="palm_center">
  </link>
  <joint name="wrist_marker" type="fixed">
    <parent link="sdh_palm"/><child link="wrist"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="wrist">
  </link>
</robot>
