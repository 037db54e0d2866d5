<!--
  Testbed scene: floor, a table with the robot mount, one light and the fixed "perception" camera.

  World frame: z up, metres. The human area is around the origin; a human stands there facing +x.
  The table stands in front of the human (x 0.95..1.65 m, top at 0.75 m); the robot is attached at the
  frame "robot_mount" on the table edge that faces the human, turned to face -x (see sim/assets.py).

  Collision convention (bit 1: world and robot, bit 2: human):
    scene geoms  contype=1 conaffinity=1, group 0
    robot geoms  contype=1 conaffinity=3, group 1   (arm7.xml: collides with the scene and the human)
    human geoms  contype=2 conaffinity=0, group 2   (added by sim/human.py: touches the robot only)
    avatar geoms contype=0 conaffinity=1, group 4   (avatar.xml: collides with the scene, not itself)
    visual-only  contype=0 conaffinity=0, group 3   (markers; never collide, never block a line of sight)

  Rendering is kept cheap: no shadows, no reflections.
-->
<mujoco model="testbed_scene">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast"/>

  <visual>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5" specular="0 0 0"/>
    <quality shadowsize="0"/>
    <global offwidth="640" offheight="480"/>
  </visual>

  <asset>
    <texture name="sky" type="skybox" builtin="gradient" width="64" height="64" rgb1="0.78 0.82 0.88"
             rgb2="0.45 0.5 0.56"/>
    <texture name="floor_grid" type="2d" builtin="checker" width="256" height="256"
             rgb1="0.42 0.45 0.48" rgb2="0.36 0.39 0.42"/>
    <material name="floor" texture="floor_grid" texrepeat="8 8" reflectance="0"/>
    <material name="wood" rgba="0.55 0.40 0.28 1" reflectance="0"/>
    <material name="metal" rgba="0.35 0.35 0.38 1" reflectance="0"/>
  </asset>

  <default>
    <default class="scene">
      <geom contype="1" conaffinity="1" group="0" condim="3" friction="1 0.005 0.0001"/>
    </default>
  </default>

  <worldbody>
    <light name="sun" directional="true" pos="0 0 4" dir="0.2 0.1 -1" castshadow="false"
           diffuse="0.7 0.7 0.7" specular="0 0 0"/>
    <geom name="floor" class="scene" type="plane" size="0 0 0.05" material="floor"/>

    <!-- Table: top 0.70 x 0.90 m, 4 cm thick, upper face at z = 0.75 m. -->
    <geom name="table_top" class="scene" type="box" pos="1.30 0 0.73" size="0.35 0.45 0.02" material="wood"/>
    <geom name="table_leg_fl" class="scene" type="box" pos="1.00 0.40 0.355" size="0.025 0.025 0.355" material="metal"/>
    <geom name="table_leg_fr" class="scene" type="box" pos="1.00 -0.40 0.355" size="0.025 0.025 0.355" material="metal"/>
    <geom name="table_leg_bl" class="scene" type="box" pos="1.60 0.40 0.355" size="0.025 0.025 0.355" material="metal"/>
    <geom name="table_leg_br" class="scene" type="box" pos="1.60 -0.40 0.355" size="0.025 0.025 0.355" material="metal"/>

    <!-- Robot mount on the table top, facing the human (-x). -->
    <frame name="robot_mount" pos="1.10 0 0.75" euler="0 0 3.14159265358979"/>
    <site name="robot_mount" pos="1.10 0 0.75" euler="0 0 3.14159265358979" size="0.01" group="5"/>

    <!-- Perception camera: front-right of the human area, looking at the chest of a human at the origin. -->
    <camera name="perception" mode="fixed" pos="2.6 -1.6 1.8" fovy="60"
            xyaxes="0.5391 0.8423 0 -0.2319 0.1484 0.9614"/>
    <camera name="overview" mode="fixed" pos="0.6 -3.4 2.2" xyaxes="1 0 0 0 0.45 0.89" fovy="55"/>
  </worldbody>
</mujoco>
