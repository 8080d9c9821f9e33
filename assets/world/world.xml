<!--
  The redsim world: floor, table, motorised turntable, lights and the dataset camera.
  The robot (../ur5e/ur5e.xml + ../gripper_2f85/gripper.xml) is attached at site `robot_mount`
  and the clutter objects are added by redsim.scene (MjSpec composition); this file alone is
  the empty world. scene.xml beside it is the world with the robot, for viewers.

  Frames: world z up, floor at z = 0, table top at z = 0.72 m. The turntable centre is at
  world (0, 0); its top surface (site `turntable_top`, the centre of the viewing
  hemisphere) is at z = 0.75 m. The RED rig moves the camera on one arc (radius 0.5 m,
  elevation 30..70 deg) and turns the turntable for azimuth; our arc is the one at world
  azimuth 180 deg (camera on the -x side). The robot base stands on the table at
  (-0.55, -0.35), 0.65 m from the turntable axis and beside the arc's plane, facing the
  turntable: from there the wrist camera reaches every viewpoint of that arc (a base on the
  arc's plane must fold the wrist onto the shoulder at low elevations), and top-down grasps
  reach the whole platter (tests/test_robot.py checks both with IK).
  RED's turntable is a 40 cm disc; ours has radius 0.2 m and turns about +z (hinge `turntable`,
  position servo `turntable`, angle [rad]).
-->
<mujoco model="redsim_world">
  <compiler angle="radian" autolimits="true"/>
  <!-- No noslip iterations (they triple the cost of a resting pile); creep of resting objects is
       kept below a millimetre over 15 s by the stiffer contact impedance of the objects, the table and
       the platter (solimp 0.95 0.99). -->
  <option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="10"/>
  <statistic center="0 0 0.8" extent="1.0"/>

  <visual>
    <global offwidth="1280" offheight="960" azimuth="150" elevation="-30"/>
    <!-- near/far clip are fractions of statistic/extent (1 m): 0.02 m .. 10 m -->
    <map znear="0.02" zfar="10"/>
    <quality shadowsize="0" offsamples="0" numslices="64"/>
    <headlight ambient="0.25 0.25 0.25" diffuse="0.3 0.3 0.3" specular="0.05 0.05 0.05"/>
    <rgba haze="0.8 0.82 0.85 1"/>
  </visual>

  <default>
    <default class="world">
      <!-- condim 6: the table and the platter's rubber mat resist rolling (1 mm lever arm),
           so a dropped orange or a can on its side comes to rest as it would on a real mat. -->
      <geom contype="1" conaffinity="1" condim="6" friction="0.7 0.01 0.001" solimp="0.95 0.99 0.001"/>
    </default>
    <default class="dataset_d435">
      <!-- Same lens as gripper.xml's wrist_camera (see there for the principal-point sign). -->
      <camera resolution="640 480" sensorsize="0.00384 0.00288" focalpixel="615.747 616.041"
              principalpixel="2.483 -2.222"/>
    </default>
  </default>

  <asset>
    <texture name="sky" type="skybox" builtin="flat" rgb1="0.80 0.82 0.85" rgb2="0.80 0.82 0.85" width="16" height="16"/>
    <texture name="floor_tex" type="2d" builtin="checker" rgb1="0.42 0.44 0.46" rgb2="0.36 0.38 0.40"
             width="256" height="256"/>
    <material name="floor_mat" texture="floor_tex" texrepeat="8 8" reflectance="0"/>
    <material name="table_mat" rgba="0.78 0.68 0.52 1" specular="0.1" shininess="0.1" reflectance="0"/>
    <material name="table_leg_mat" rgba="0.3 0.3 0.32 1"/>
    <material name="turntable_base_mat" rgba="0.2 0.2 0.22 1" specular="0.2"/>
    <material name="turntable_top_mat" rgba="0.82 0.82 0.80 1" specular="0.1" shininess="0.1" reflectance="0"/>
  </asset>

  <worldbody>
    <light name="key" pos="0.6 -0.8 2.2" dir="-0.3 0.4 -1" directional="true" castshadow="false"
           diffuse="0.4 0.4 0.4" specular="0.1 0.1 0.1"/>
    <light name="fill" pos="-0.8 0.9 2.0" dir="0.4 -0.4 -1" directional="true" castshadow="false"
           diffuse="0.2 0.2 0.2" specular="0 0 0"/>

    <geom name="floor" class="world" type="plane" size="4 4 0.1" material="floor_mat"/>

    <body name="table" pos="-0.25 0 0">
      <geom name="table_top" class="world" type="box" size="0.8 0.5 0.02" pos="0 0 0.70" material="table_mat"/>
      <geom name="table_leg_1" class="world" type="box" size="0.03 0.03 0.34" pos="0.74 0.44 0.34" material="table_leg_mat"/>
      <geom name="table_leg_2" class="world" type="box" size="0.03 0.03 0.34" pos="0.74 -0.44 0.34" material="table_leg_mat"/>
      <geom name="table_leg_3" class="world" type="box" size="0.03 0.03 0.34" pos="-0.74 0.44 0.34" material="table_leg_mat"/>
      <geom name="table_leg_4" class="world" type="box" size="0.03 0.03 0.34" pos="-0.74 -0.44 0.34" material="table_leg_mat"/>
    </body>

    <body name="turntable_base" pos="0 0 0.72">
      <geom name="turntable_base" class="world" type="cylinder" size="0.17 0.01" pos="0 0 0.01"
            material="turntable_base_mat"/>
      <body name="turntable" pos="0 0 0.02">
        <inertial pos="0 0 0.005" mass="1.5" diaginertia="0.015 0.015 0.03"/>
        <joint name="turntable" type="hinge" axis="0 0 1" damping="2" armature="0.05"/>
        <geom name="turntable_platter" class="world" type="cylinder" size="0.2 0.005" pos="0 0 0.005"
              friction="0.8 0.01 0.001" material="turntable_top_mat"/>
        <site name="turntable_top" pos="0 0 0.01" size="0.005" group="5"/>
      </body>
    </body>

    <!-- yaw 3.7083 rad: the arm's home pose points at the turntable -->
    <site name="robot_mount" pos="-0.55 -0.35 0.72" quat="0.279588 0 0 -0.960120" size="0.01" group="5"/>

    <!-- The dataset camera: redsim.render moves it to each hemisphere viewpoint. -->
    <camera name="view_camera" class="dataset_d435" pos="-0.5 0 1.0" xyaxes="0 -1 0 0.5 0 0.866"/>
  </worldbody>

  <actuator>
    <position name="turntable" joint="turntable" kp="60" kv="8" ctrlrange="-6.28319 6.28319"
              forcerange="-10 10"/>
  </actuator>
</mujoco>
