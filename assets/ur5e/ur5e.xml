<!--
  Universal Robots UR5e, arm only (no gripper, no world). Written for redsim.

  Kinematics: the published UR5e DH parameters (Universal Robots, "DH parameters for
  calculations of kinematics and dynamics"):
      d1 = 0.1625, a2 = -0.425, a3 = -0.3922, d4 = 0.1333, d5 = 0.0997, d6 = 0.0996 m
      alpha1 = pi/2, alpha4 = pi/2, alpha5 = -pi/2 (all other a, d, alpha are zero).
  Each link body sits at DH frame i-1 and turns about its local z (joint i); its child
  is offset by Tz(d_i) Tx(a_i) Rx(alpha_i). With joint angle = DH theta (zero offsets),
  the pose of `attachment_site` equals the DH forward kinematics T_0^6.

  Masses and centres of mass: the same UR page (link 1..6: 3.761, 8.058, 2.846, 1.37,
  1.3, 0.365 kg), the centres of mass re-expressed in each body frame. Inertias are
  those of a solid cylinder of the link's size (UR does not publish tensors there).
  Joint limits: UR5e datasheet, +-360 deg on every joint; the elbow is limited to
  +-180 deg, beyond which the forearm runs into the upper arm. Torque limits: 150 Nm
  (base, shoulder, elbow), 28 Nm (wrists). Max joint speeds: 180 deg/s.

  Geometry is primitive (cylinders and capsules) with the real link radii; the tube
  offsets (0.138, -0.131, 0.127 m) reproduce the arm's physical silhouette.
-->
<mujoco model="ur5e">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="ur5e">
      <joint axis="0 0 1" armature="0.1" damping="2" frictionloss="0.5" range="-6.28319 6.28319"
             actuatorfrcrange="-150 150"/>
      <motor ctrlrange="-150 150"/>
      <default class="ur5e_wrist">
        <joint armature="0.05" damping="0.5" frictionloss="0.1" actuatorfrcrange="-28 28"/>
        <motor ctrlrange="-28 28"/>
      </default>
      <default class="visual">
        <geom type="cylinder" contype="0" conaffinity="0" group="2" density="0" material="ur_grey"/>
      </default>
      <default class="collision">
        <geom type="cylinder" group="3" density="0" contype="1" conaffinity="1" rgba="0.8 0.3 0.3 0.4"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="ur_grey" rgba="0.72 0.74 0.76 1" specular="0.3" shininess="0.3"/>
    <material name="ur_blue" rgba="0.21 0.47 0.69 1" specular="0.3" shininess="0.3"/>
    <material name="ur_black" rgba="0.12 0.12 0.13 1" specular="0.2" shininess="0.2"/>
  </asset>

  <worldbody>
    <body name="base" childclass="ur5e">
      <inertial pos="0 0 0.04" mass="4.0" diaginertia="0.00443 0.00443 0.0072"/>
      <geom name="base_visual" class="visual" size="0.075 0.045" pos="0 0 0.045" material="ur_black"/>
      <geom name="base_collision" class="collision" size="0.075 0.045" pos="0 0 0.045"/>

      <!-- link 1: DH frame 0; child offset (0, 0, d1) Rx(pi/2) -->
      <body name="shoulder_link">
        <inertial pos="0 -0.00193 0.13689" mass="3.761" diaginertia="0.01044 0.01044 0.00677"/>
        <joint name="shoulder_pan_joint"/>
        <geom name="shoulder_visual" class="visual" size="0.06 0.045" pos="0 0 0.135" material="ur_blue"/>
        <geom name="shoulder_cap_visual" class="visual" size="0.06 0.0725" pos="0 -0.0125 0.1625"
              quat="0.707107 0.707107 0 0"/>
        <geom name="shoulder_collision" class="collision" size="0.06 0.045" pos="0 0 0.135"/>
        <geom name="shoulder_cap_collision" class="collision" size="0.06 0.0725" pos="0 -0.0125 0.1625"
              quat="0.707107 0.707107 0 0"/>

        <!-- link 2 (upper arm): DH frame 1; child offset (a2, 0, 0) -->
        <body name="upper_arm_link" pos="0 0 0.1625" quat="0.707107 0.707107 0 0">
          <inertial pos="-0.2125 0 0.11336" mass="8.058" diaginertia="0.01175 0.1272 0.1272"/>
          <joint name="shoulder_lift_joint"/>
          <geom name="upper_arm_tube_visual" class="visual" type="capsule" size="0.054"
                fromto="-0.045 0 0.138 -0.38 0 0.138"/>
          <geom name="elbow_visual" class="visual" size="0.055 0.045" pos="-0.425 0 0.12" material="ur_blue"/>
          <geom name="upper_arm_tube_collision" class="collision" type="capsule" size="0.054"
                fromto="-0.045 0 0.138 -0.38 0 0.138"/>
          <geom name="elbow_collision" class="collision" size="0.055 0.045" pos="-0.425 0 0.12"/>

          <!-- link 3 (forearm): DH frame 2; child offset (a3, 0, 0) -->
          <body name="forearm_link" pos="-0.425 0 0">
            <inertial pos="-0.2422 0 0.0265" mass="2.846" diaginertia="0.00228 0.0376 0.0376"/>
            <joint name="elbow_joint" range="-3.14159 3.14159"/>
            <geom name="forearm_tube_visual" class="visual" type="capsule" size="0.038"
                  fromto="-0.06 0 0.007 -0.35 0 0.007"/>
            <geom name="forearm_joint_visual" class="visual" size="0.045 0.04" pos="0 0 0.035"/>
            <geom name="forearm_tube_collision" class="collision" type="capsule" size="0.038"
                  fromto="-0.06 0 0.007 -0.35 0 0.007"/>

            <!-- link 4 (wrist 1): DH frame 3; child offset (0, 0, d4) Rx(pi/2) -->
            <body name="wrist_1_link" pos="-0.3922 0 0">
              <inertial pos="0 -0.01634 0.1315" mass="1.37" diaginertia="0.00234 0.00234 0.00139"/>
              <joint name="wrist_1_joint" class="ur5e_wrist"/>
              <geom name="wrist_1_visual" class="visual" size="0.04 0.0655" pos="0 0 0.0715" material="ur_blue"/>
              <geom name="wrist_1_collision" class="collision" size="0.04 0.0655" pos="0 0 0.0715"/>

              <!-- link 5 (wrist 2): DH frame 4; child offset (0, 0, d5) Rx(-pi/2) -->
              <body name="wrist_2_link" pos="0 0 0.1333" quat="0.707107 0.707107 0 0">
                <inertial pos="0 0.01634 0.0979" mass="1.3" diaginertia="0.00222 0.00222 0.00132"/>
                <joint name="wrist_2_joint" class="ur5e_wrist"/>
                <geom name="wrist_2_visual" class="visual" size="0.04 0.053" pos="0 0 0.0547"/>
                <geom name="wrist_2_collision" class="collision" size="0.04 0.042" pos="0 0 0.0657"/>

                <!-- link 6 (wrist 3): DH frame 5; the flange is DH frame 6 at (0, 0, d6) -->
                <body name="wrist_3_link" pos="0 0 0.0997" quat="0.707107 -0.707107 0 0">
                  <inertial pos="0 0 0.098441" mass="0.365" diaginertia="0.000212 0.000212 0.00037"/>
                  <joint name="wrist_3_joint" class="ur5e_wrist"/>
                  <geom name="wrist_3_visual" class="visual" size="0.038 0.0215" pos="0 0 0.0781" material="ur_black"/>
                  <geom name="wrist_3_collision" class="collision" size="0.038 0.0215" pos="0 0 0.0781"/>
                  <site name="attachment_site" pos="0 0 0.0996" size="0.005" rgba="1 0 0 1" group="5"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <contact>
    <!-- The compact wrist housings touch by construction; MuJoCo already skips parent-child pairs. -->
    <exclude name="exclude_forearm_wrist_2" body1="forearm_link" body2="wrist_2_link"/>
    <exclude name="exclude_wrist_1_wrist_3" body1="wrist_1_link" body2="wrist_3_link"/>
    <exclude name="exclude_upper_arm_wrist_1" body1="upper_arm_link" body2="wrist_1_link"/>
  </contact>

  <actuator>
    <!-- Torque motors; redsim.control closes the PID loop at the physics rate. -->
    <motor name="shoulder_pan" joint="shoulder_pan_joint" class="ur5e"/>
    <motor name="shoulder_lift" joint="shoulder_lift_joint" class="ur5e"/>
    <motor name="elbow" joint="elbow_joint" class="ur5e"/>
    <motor name="wrist_1" joint="wrist_1_joint" class="ur5e_wrist"/>
    <motor name="wrist_2" joint="wrist_2_joint" class="ur5e_wrist"/>
    <motor name="wrist_3" joint="wrist_3_joint" class="ur5e_wrist"/>
  </actuator>

  <keyframe>
    <!-- In redsim's world (scene.xml mount) this pose points the wrist camera at the turntable
         from about elevation 50 deg: a safe start for every task. -->
    <key name="home" qpos="0.38 -1.88 2.18 -2.33 -2.12 2.39" ctrl="0 0 0 0 0 0"/>
  </keyframe>
</mujoco>
