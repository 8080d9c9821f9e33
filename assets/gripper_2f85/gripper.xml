<!--
  A parallel-jaw gripper modelled on the Robotiq 2F-85, with the wrist camera. Written for redsim.

  Frame of `gripper_base` = the UR5e tool flange (attach it at `attachment_site`):
    +z  approach axis (out of the flange),
    +y  closing axis: `left_finger` sits at +y, `right_finger` at -y; each finger's slide
        joint is its pad's distance from the axis (0 closed .. 0.0425 m open), so the
        opening width is left + right (tendon `opening`).
    +x  completes the right-handed frame; the camera is mounted on the -x side.
  Dimensions (Robotiq 2F-85 datasheet, rounded): stroke 85 mm, mass 0.925 kg,
  grip force 20-235 N; the redsim actuator is limited to 100 N so grasps stay gentle.
  Finger geometry, also the GPD hand geometry used by redsim.grasping
  (read it with redsim.assets.robot.gripper_geometry(), never copy it by hand):
    finger width  10 mm along y (7 mm finger + 3 mm pad),
    hand depth    60 mm along z (finger root at z = 0.092 m, tip at z = 0.152 m),
    hand height   22 mm along x,
    max aperture  85 mm between the pad faces (each finger slides 0..42.5 mm).
  Site `tcp`: the tool centre point, on the approach axis between the finger pads,
  at the middle of the pads (z = 0.132 m from the flange).
  Camera `wrist_camera`: an Intel RealSense D435 colour camera (RED's sensor) on the
  -x side of the housing, looking along +z, image "down" towards the gripper axis.
  Its intrinsics are RED's: fx 615.747, fy 616.041, cx 317.017, cy 241.722 px at 640 x 480.
-->
<mujoco model="gripper_2f85">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="gripper">
      <geom contype="1" conaffinity="1" group="3" density="0" friction="0.6 0.01 0.0001"/>
      <joint type="slide" armature="0.01" damping="40" range="0 0.0425"/>
      <default class="gripper_visual">
        <geom contype="0" conaffinity="0" group="2" density="0" material="gripper_black"/>
      </default>
      <default class="gripper_collision">
        <geom rgba="0.8 0.3 0.3 0.4"/>
      </default>
      <default class="gripper_pad">
        <!-- silicone fingertip pads: high friction, torsional friction for stable grasps -->
        <geom type="box" rgba="0.8 0.3 0.3 0.4" condim="4" friction="1.0 0.02 0.0001" solref="0.004 1" solimp="0.95 0.99 0.001"
              priority="1"/>
      </default>
    </default>
    <default class="d435">
      <!-- sensorsize is only a scale (6 um pixels); focalpixel/principalpixel set the projection.
           principalpixel = ((W - 1)/2 - cx, (H - 1)/2 - cy) with OpenCV's pixel-centre cx, cy:
           MuJoCo's offset of the image centre from the principal point (its sign convention is
           pinned by the projection test in tests/test_render.py). -->
      <camera resolution="640 480" sensorsize="0.00384 0.00288" focalpixel="615.747 616.041"
              principalpixel="2.483 -2.222"/>
    </default>
  </default>

  <asset>
    <material name="gripper_black" rgba="0.10 0.10 0.11 1" specular="0.2" shininess="0.2"/>
    <material name="gripper_grey" rgba="0.55 0.56 0.58 1" specular="0.4" shininess="0.4"/>
    <material name="pad_rubber" rgba="0.25 0.25 0.27 1" specular="0.05" shininess="0.05"/>
    <material name="camera_case" rgba="0.35 0.36 0.38 1" specular="0.3" shininess="0.3"/>
  </asset>

  <worldbody>
    <body name="gripper_base" childclass="gripper">
      <inertial pos="0 0 0.05" mass="0.83" diaginertia="0.0012 0.0012 0.0008"/>
      <geom name="coupling_visual" class="gripper_visual" type="cylinder" size="0.0375 0.006" pos="0 0 0.006"
            material="gripper_grey"/>
      <geom name="housing_visual" class="gripper_visual" type="box" size="0.033 0.045 0.04" pos="0 0 0.052"/>
      <geom name="housing_collision" class="gripper_collision" type="box" size="0.033 0.045 0.046" pos="0 0 0.046"/>
      <!-- D435 on a bracket on the -x side of the housing -->
      <geom name="camera_visual" class="gripper_visual" type="box" size="0.0125 0.045 0.0125"
            pos="-0.0575 0 0.04" material="camera_case"/>
      <geom name="camera_collision" class="gripper_collision" type="box" size="0.0125 0.045 0.0125" pos="-0.0575 0 0.04"/>
      <camera name="wrist_camera" class="d435" pos="-0.0575 0.0 0.053" xyaxes="0 -1 0 -1 0 0"/>
      <site name="tcp" pos="0 0 0.132" size="0.004" rgba="0 1 0 1" group="5"/>

      <body name="left_finger" pos="0 0 0.092">
        <inertial pos="0 0.0065 0.03" mass="0.0475" diaginertia="2e-5 2e-5 5e-6"/>
        <joint name="left_finger_joint" axis="0 1 0"/>
        <geom name="left_finger_visual" class="gripper_visual" type="box" size="0.011 0.0035 0.03"
              pos="0 0.0065 0.03" material="gripper_grey"/>
        <geom name="left_finger_collision" class="gripper_collision" type="box" size="0.011 0.0035 0.03" pos="0 0.0065 0.03"/>
        <geom name="left_pad_visual" class="gripper_visual" type="box" size="0.011 0.0015 0.02"
              pos="0 0.0015 0.04" material="pad_rubber"/>
        <geom name="left_pad" class="gripper_pad" size="0.011 0.0015 0.02" pos="0 0.0015 0.04"/>
      </body>
      <body name="right_finger" pos="0 0 0.092">
        <inertial pos="0 -0.0065 0.03" mass="0.0475" diaginertia="2e-5 2e-5 5e-6"/>
        <joint name="right_finger_joint" axis="0 -1 0"/>
        <geom name="right_finger_visual" class="gripper_visual" type="box" size="0.011 0.0035 0.03"
              pos="0 -0.0065 0.03" material="gripper_grey"/>
        <geom name="right_finger_collision" class="gripper_collision" type="box" size="0.011 0.0035 0.03" pos="0 -0.0065 0.03"/>
        <geom name="right_pad_visual" class="gripper_visual" type="box" size="0.011 0.0015 0.02"
              pos="0 -0.0015 0.04" material="pad_rubber"/>
        <geom name="right_pad" class="gripper_pad" size="0.011 0.0015 0.02" pos="0 -0.0015 0.04"/>
      </body>
    </body>
  </worldbody>

  <contact>
    <exclude name="exclude_left_right_finger" body1="left_finger" body2="right_finger"/>
    <exclude name="exclude_base_left_finger" body1="gripper_base" body2="left_finger"/>
    <exclude name="exclude_base_right_finger" body1="gripper_base" body2="right_finger"/>
  </contact>

  <tendon>
    <!-- opening width between the pad faces [m] -->
    <fixed name="opening">
      <joint joint="left_finger_joint" coef="1"/>
      <joint joint="right_finger_joint" coef="1"/>
    </fixed>
  </tendon>

  <equality>
    <joint name="finger_mimic" joint1="right_finger_joint" joint2="left_finger_joint" polycoef="0 1 0 0 0"
           solref="0.005 1"/>
  </equality>

  <actuator>
    <!-- ctrl: the commanded opening width [m], 0 (closed) .. 0.085 (open); squeeze force
         limited to 100 N: closing on an object squeezes it with min(kp * width, 100) N -->
    <position name="gripper" tendon="opening" ctrlrange="0 0.085" kp="2500" kv="20" forcerange="-100 100"/>
  </actuator>
</mujoco>
