<?xml version="1.0"?>
<!--
  Staubli RX90(B): kinematic chain only (no meshes, no inertias).

  Built from the modified (Craig) DH table of robotkinematicscatalogue,
  __industrialRobots/Staubli_RX90B.py:
    i  alpha(i-1)  a(i-1)  d(i)    theta offset
    1     0         0      0         0
    2   -90         0      0       -90
    3     0       0.45     0       -90
    4   -90         0     0.45       0
    5   +90         0      0         0
    6   -90         0     0.085    180
  Each joint origin below is Rx(alpha) * Trans(a, 0, d) * Rz(theta offset) of that row, so the
  angles of this model are zero with the arm straight up (the V+ READY pose).

  The root link "world" is the V+ World frame: origin at the shoulder (the J1 and J2 axes
  intersect there), 420 mm above the mounting face (link "mounting_face").

  Joint limits are in this model's angles (zero = straight up), the RX90B ranges of the same
  catalogue file: J1 +-160, J2 +-137.5, J3 +-142.5, J4 +-270, J5 -105/+120, J6 +-270 degrees.
  In the V+ convention (q_V+ = q_model - (0, 90, -90, 0, 0, 0)) J2 is -227.5/+47.5 and J3
  -52.5/+232.5: a real V+ reading with J3 = 143.465 degrees (sdobz/staubli_robot,
  writeup/07-implementation.md) rules out reading the catalogue's ranges as V+ values. Velocities are the maximum joint speeds
  356, 356, 296, 409, 480, 1125 deg/s (dimpap5555/Staubli-RX90L-Simulator rx90l.py; uncertain).
  The daemon takes its ranges and speeds from the [arm] configuration table, whose defaults are
  these ranges and half these speeds; the values here serve tools that read URDF.
  Effort is not modelled (0): this model is used for kinematics only.

  Collision geometry (the <collision> elements below; issue 20). The lengths follow the chain
  above (upper arm 0.45 m, forearm 0.45 m to the wrist centre, wrist centre to flange 0.085 m,
  shoulder 0.42 m above the mounting face: robotkinematicscatalogue Staubli_RX90B.py). No
  published source gives the RX90's link widths: the radii are estimates, generous, and each
  includes a margin of 10 mm (COLLISION_MARGIN_M in rx90tui/arm/collision.py says the same),
  so a distance of zero still leaves about 10 mm of air between the real parts.
    mounting_face  base column, cylinder r 0.16 (0.15 + margin), from the mounting face up to
                   200 mm (World z -0.42 .. -0.22)
    link1          shoulder column, cylinder r 0.15 about J1, World z -0.22 .. +0.05; and the
                   J2 housing, cylinder r 0.13 along J2, 0.34 long
    link2          upper arm, cylinder r 0.10 from the J2 axis to the J3 axis (0.45 m)
    link3          elbow and forearm root, cylinder r 0.09, 0.22 m from the J3 axis
    link4          forearm (turns with J4), cylinder r 0.07, from 0.23 m to 0.05 m before the
                   wrist centre
    link5          wrist, sphere r 0.07 at the wrist centre
    link6          flange, cylinder r 0.045, 0.03 thick behind the flange face
  Pairs never checked (rx90tui/arm/collision.py, NEVER_CHECKED): links next to each other in
  the chain (they touch by construction), mounting_face-link2 and link2-link4 (on the real
  arm the upper arm is mounted beside the shoulder and the forearm folds alongside it: the J2
  and J3 ranges are their stops), link3-link5 and link4-link6 (their
  distance is fixed by the chain or only the wrist's own range limits it).
-->
<robot name="staubli_rx90">
  <link name="world"/>
  <link name="mounting_face">
    <collision name="base">
      <origin xyz="0 0 0.10" rpy="0 0 0"/>
      <geometry><cylinder radius="0.16" length="0.20"/></geometry>
    </collision>
  </link>
  <link name="link1">
    <collision name="shoulder_column">
      <origin xyz="0 0 -0.085" rpy="0 0 0"/>
      <geometry><cylinder radius="0.15" length="0.27"/></geometry>
    </collision>
    <collision name="shoulder_housing">
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.13" length="0.34"/></geometry>
    </collision>
  </link>
  <link name="link2">
    <collision name="upper_arm">
      <origin xyz="0.225 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.10" length="0.45"/></geometry>
    </collision>
  </link>
  <link name="link3">
    <collision name="elbow">
      <origin xyz="0 0.11 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.09" length="0.22"/></geometry>
    </collision>
  </link>
  <link name="link4">
    <collision name="forearm">
      <origin xyz="0 0 -0.14" rpy="0 0 0"/>
      <geometry><cylinder radius="0.07" length="0.18"/></geometry>
    </collision>
  </link>
  <link name="link5">
    <collision name="wrist">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.07"/></geometry>
    </collision>
  </link>
  <link name="link6">
    <collision name="flange">
      <origin xyz="0 0 -0.015" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.03"/></geometry>
    </collision>
  </link>
  <link name="flange"/>

  <joint name="mounting" type="fixed">
    <parent link="world"/>
    <child link="mounting_face"/>
    <origin xyz="0 0 -0.42" rpy="0 0 0"/>
  </joint>

  <joint name="joint1" type="revolute">
    <parent link="world"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.792526803190927" upper="2.792526803190927" velocity="6.213372137099813" effort="0"/>
  </joint>

  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 -1.5707963267948966 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.399827721492203" upper="2.399827721492203" velocity="6.213372137099813" effort="0"/>
  </joint>

  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0.45 0 0" rpy="0 0 -1.5707963267948966"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.4870941840919194" upper="2.4870941840919194" velocity="5.1661745859032155" effort="0"/>
  </joint>

  <joint name="joint4" type="revolute">
    <parent link="link3"/>
    <child link="link4"/>
    <origin xyz="0 0.45 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-4.71238898038469" upper="4.71238898038469" velocity="7.138396640656808" effort="0"/>
  </joint>

  <joint name="joint5" type="revolute">
    <parent link="link4"/>
    <child link="link5"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.8325957145940461" upper="2.0943951023931953" velocity="8.377580409572781" effort="0"/>
  </joint>

  <joint name="joint6" type="revolute">
    <parent link="link5"/>
    <child link="link6"/>
    <origin xyz="0 0.085 0" rpy="1.5707963267948966 0 3.141592653589793"/>
    <axis xyz="0 0 1"/>
    <limit lower="-4.71238898038469" upper="4.71238898038469" velocity="19.634954084936208" effort="0"/>
  </joint>

  <joint name="flange_mount" type="fixed">
    <parent link="link6"/>
    <child link="flange"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
</robot>
