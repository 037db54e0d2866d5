<!--
  avatar: a humanoid for whole-body teleoperation retargeting (about 1.69 m tall, 71 kg).
  Own frame: z up, the avatar faces +x with its left towards +y; at qpos = 0 it stands upright with the
  arms hanging and the soles on z = 0 (pelvis 0.92 m above the ground).
  Joints: pelvis free joint "root"; spine abdomen_{x,y,z} (at the pelvis) and chest_{x,y,z} (0.22 m up);
  neck_{x,y,z}; per side shoulder_{flex,abd,rot}, elbow, hip_{flex,abd,rot}, knee, ankle_{pitch,roll}
  (hinges; positive flex = anatomical flexion, positive abd = away from the midline).
  Segment lengths [m]: hip half-width 0.11, thigh 0.42, shin 0.43, lumbar 0.22, chest to neck 0.25,
  neck to head 0.12, chest to shoulder 0.284 (0.148 out, 0.242 up), upper arm 0.29, forearm 0.26.
  Keypoint sites (at joint centres): pelvis, chest, neck, head, {left,right}_{hip,knee,foot (ankle),
  shoulder,elbow,hand (wrist)}.
  Actuation: a position actuator on every hinge (ctrlrange = joint range, critically damped); every body
  has gravcomp="1" (a puppet: gravity does not pull the limbs off their targets). The root is held by the
  weld "avatar_root" to the mocap body "avatar_anchor": drive the pelvis by moving the anchor
  (data.mocap_pos / data.mocap_quat), e.g. to the retargeted pelvis pose.
  Collision: avatar geoms are in group 4 with contype=0 conaffinity=1: they touch the scene (contype 1)
  and the robot, but not each other and not a human (contype 2).
-->
<mujoco model="avatar">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast"/>
  <asset>
    <material name="avatar_skin" rgba="0.30 0.55 0.80 1" reflectance="0"/>
  </asset>
  <default>
    <default class="avatar">
      <geom group="4" contype="0" conaffinity="1" condim="3" friction="1 0.005 0.0001" material="avatar_skin"/>
      <site group="4" rgba="1 0.8 0.1 1"/>
      <joint type="hinge" damping="0.5" armature="0.03"/>
      <position dampratio="1" inheritrange="1"/>
      <default class="avatar_abdomen">
        <joint damping="1.0" armature="0.1"/>
        <position kp="6000" forcerange="-2000 2000"/>
      </default>
      <default class="avatar_chest">
        <joint damping="1.0" armature="0.05"/>
        <position kp="2000" forcerange="-1000 1000"/>
      </default>
      <default class="avatar_neck">
        <joint damping="0.5" armature="0.02"/>
        <position kp="200" forcerange="-150 150"/>
      </default>
      <default class="avatar_shoulder">
        <joint damping="0.5" armature="0.03"/>
        <position kp="500" forcerange="-400 400"/>
      </default>
      <default class="avatar_elbow">
        <joint damping="0.5" armature="0.03"/>
        <position kp="150" forcerange="-200 200"/>
      </default>
      <default class="avatar_hip">
        <joint damping="1.0" armature="0.1"/>
        <position kp="3000" forcerange="-2000 2000"/>
      </default>
      <default class="avatar_knee">
        <joint damping="1.0" armature="0.05"/>
        <position kp="600" forcerange="-800 800"/>
      </default>
      <default class="avatar_ankle">
        <joint damping="0.5" armature="0.02"/>
        <position kp="150" forcerange="-200 200"/>
      </default>
    </default>
  </default>
  <worldbody>
    <body name="avatar_anchor" mocap="true" pos="0 0 0.92"/>
    <body name="pelvis" pos="0 0 0.92" childclass="avatar" gravcomp="1">
      <freejoint name="root"/>
      <site name="pelvis" size="0.02"/>
      <geom name="pelvis" type="capsule" fromto="0 -0.09 0.02 0 0.09 0.02" size="0.09" mass="10"/>
      <body name="abdomen" pos="0 0 0" gravcomp="1">
        <joint name="abdomen_x" class="avatar_abdomen" axis="1 0 0" range="-0.6 0.6"/>
        <joint name="abdomen_y" class="avatar_abdomen" axis="0 1 0" range="-0.5 1.2"/>
        <joint name="abdomen_z" class="avatar_abdomen" axis="0 0 1" range="-0.8 0.8"/>
        <geom name="abdomen" type="capsule" fromto="0 0 0.08 0 0 0.17" size="0.1" mass="8"/>
        <body name="chest" pos="0 0 0.22" gravcomp="1">
          <site name="chest" size="0.02"/>
          <joint name="chest_x" class="avatar_chest" axis="1 0 0" range="-0.5 0.5"/>
          <joint name="chest_y" class="avatar_chest" axis="0 1 0" range="-0.4 0.8"/>
          <joint name="chest_z" class="avatar_chest" axis="0 0 1" range="-0.6 0.6"/>
          <geom name="chest" type="capsule" fromto="0 -0.08 0.14 0 0.08 0.14" size="0.11" mass="16"/>
          <body name="neck" pos="0 0 0.25" gravcomp="1">
            <site name="neck" size="0.02"/>
            <joint name="neck_x" class="avatar_neck" axis="1 0 0" range="-0.6 0.6"/>
            <joint name="neck_y" class="avatar_neck" axis="0 1 0" range="-0.6 0.9"/>
            <joint name="neck_z" class="avatar_neck" axis="0 0 1" range="-1.2 1.2"/>
            <geom name="neck" type="capsule" fromto="0 0 0.02 0 0 0.09" size="0.045" mass="1"/>
            <geom name="head" type="sphere" pos="0.02 0 0.2" size="0.1" mass="4"/>
            <site name="head" pos="0 0 0.12" size="0.02"/>
          </body>
          <body name="left_upper_arm" pos="0 0.148 0.242" gravcomp="1">
            <site name="left_shoulder" size="0.02"/>
            <joint name="left_shoulder_flex" class="avatar_shoulder" axis="0 -1 0" range="-1.0 3.1"/>
            <joint name="left_shoulder_abd" class="avatar_shoulder" axis="1 0 0" range="-0.4 3.0"/>
            <joint name="left_shoulder_rot" class="avatar_shoulder" axis="0 0 1" range="-1.6 1.6"/>
            <geom name="left_upper_arm" type="capsule" fromto="0 0 -0.03 0 0 -0.26" size="0.045" mass="2.0"/>
            <body name="left_forearm" pos="0 0 -0.29" gravcomp="1">
              <site name="left_elbow" size="0.02"/>
              <joint name="left_elbow" class="avatar_elbow" axis="0 -1 0" range="0 2.6"/>
              <geom name="left_forearm" type="capsule" fromto="0 0 -0.02 0 0 -0.23" size="0.037" mass="1.2"/>
              <geom name="left_hand" type="sphere" pos="0 0 -0.30" size="0.045" mass="0.4"/>
              <site name="left_hand" pos="0 0 -0.26" size="0.02"/>
            </body>
          </body>
          <body name="right_upper_arm" pos="0 -0.148 0.242" gravcomp="1">
            <site name="right_shoulder" size="0.02"/>
            <joint name="right_shoulder_flex" class="avatar_shoulder" axis="0 -1 0" range="-1.0 3.1"/>
            <joint name="right_shoulder_abd" class="avatar_shoulder" axis="-1 0 0" range="-0.4 3.0"/>
            <joint name="right_shoulder_rot" class="avatar_shoulder" axis="0 0 1" range="-1.6 1.6"/>
            <geom name="right_upper_arm" type="capsule" fromto="0 0 -0.03 0 0 -0.26" size="0.045" mass="2.0"/>
            <body name="right_forearm" pos="0 0 -0.29" gravcomp="1">
              <site name="right_elbow" size="0.02"/>
              <joint name="right_elbow" class="avatar_elbow" axis="0 -1 0" range="0 2.6"/>
              <geom name="right_forearm" type="capsule" fromto="0 0 -0.02 0 0 -0.23" size="0.037" mass="1.2"/>
              <geom name="right_hand" type="sphere" pos="0 0 -0.30" size="0.045" mass="0.4"/>
              <site name="right_hand" pos="0 0 -0.26" size="0.02"/>
            </body>
          </body>
        </body>
      </body>
      <body name="left_thigh" pos="0 0.110 0" gravcomp="1">
        <site name="left_hip" size="0.02"/>
        <joint name="left_hip_flex" class="avatar_hip" axis="0 -1 0" range="-0.6 2.2"/>
        <joint name="left_hip_abd" class="avatar_hip" axis="1 0 0" range="-0.5 1.0"/>
        <joint name="left_hip_rot" class="avatar_hip" axis="0 0 1" range="-0.9 0.9"/>
        <geom name="left_thigh" type="capsule" fromto="0 0 -0.03 0 0 -0.39" size="0.065" mass="8.0"/>
        <body name="left_shin" pos="0 0 -0.42" gravcomp="1">
          <site name="left_knee" size="0.02"/>
          <joint name="left_knee" class="avatar_knee" axis="0 1 0" range="0 2.5"/>
          <geom name="left_shin" type="capsule" fromto="0 0 -0.03 0 0 -0.39" size="0.05" mass="3.5"/>
          <body name="left_foot" pos="0 0 -0.43" gravcomp="1">
            <site name="left_foot" size="0.02"/>
            <joint name="left_ankle_pitch" class="avatar_ankle" axis="0 1 0" range="-0.7 0.9"/>
            <joint name="left_ankle_roll" class="avatar_ankle" axis="1 0 0" range="-0.5 0.5"/>
            <geom name="left_foot" type="box" pos="0.05 0 -0.045" size="0.11 0.045 0.025" mass="1.0"/>
          </body>
        </body>
      </body>
      <body name="right_thigh" pos="0 -0.110 0" gravcomp="1">
        <site name="right_hip" size="0.02"/>
        <joint name="right_hip_flex" class="avatar_hip" axis="0 -1 0" range="-0.6 2.2"/>
        <joint name="right_hip_abd" class="avatar_hip" axis="-1 0 0" range="-0.5 1.0"/>
        <joint name="right_hip_rot" class="avatar_hip" axis="0 0 1" range="-0.9 0.9"/>
        <geom name="right_thigh" type="capsule" fromto="0 0 -0.03 0 0 -0.39" size="0.065" mass="8.0"/>
        <body name="right_shin" pos="0 0 -0.42" gravcomp="1">
          <site name="right_knee" size="0.02"/>
          <joint name="right_knee" class="avatar_knee" axis="0 1 0" range="0 2.5"/>
          <geom name="right_shin" type="capsule" fromto="0 0 -0.03 0 0 -0.39" size="0.05" mass="3.5"/>
          <body name="right_foot" pos="0 0 -0.43" gravcomp="1">
            <site name="right_foot" size="0.02"/>
            <joint name="right_ankle_pitch" class="avatar_ankle" axis="0 1 0" range="-0.7 0.9"/>
            <joint name="right_ankle_roll" class="avatar_ankle" axis="1 0 0" range="-0.5 0.5"/>
            <geom name="right_foot" type="box" pos="0.05 0 -0.045" size="0.11 0.045 0.025" mass="1.0"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <equality>
    <weld name="avatar_root" body1="avatar_anchor" body2="pelvis" solref="0.01 1"/>
  </equality>
  <actuator>
    <position name="abdomen_x" class="avatar_abdomen" joint="abdomen_x"/>
    <position name="abdomen_y" class="avatar_abdomen" joint="abdomen_y"/>
    <position name="abdomen_z" class="avatar_abdomen" joint="abdomen_z"/>
    <position name="chest_x" class="avatar_chest" joint="chest_x"/>
    <position name="chest_y" class="avatar_chest" joint="chest_y"/>
    <position name="chest_z" class="avatar_chest" joint="chest_z"/>
    <position name="neck_x" class="avatar_neck" joint="neck_x"/>
    <position name="neck_y" class="avatar_neck" joint="neck_y"/>
    <position name="neck_z" class="avatar_neck" joint="neck_z"/>
    <position name="left_shoulder_flex" class="avatar_shoulder" joint="left_shoulder_flex"/>
    <position name="left_shoulder_abd" class="avatar_shoulder" joint="left_shoulder_abd"/>
    <position name="left_shoulder_rot" class="avatar_shoulder" joint="left_shoulder_rot"/>
    <position name="left_elbow" class="avatar_elbow" joint="left_elbow"/>
    <position name="left_hip_flex" class="avatar_hip" joint="left_hip_flex"/>
    <position name="left_hip_abd" class="avatar_hip" joint="left_hip_abd"/>
    <position name="left_hip_rot" class="avatar_hip" joint="left_hip_rot"/>
    <position name="left_knee" class="avatar_knee" joint="left_knee"/>
    <position name="left_ankle_pitch" class="avatar_ankle" joint="left_ankle_pitch"/>
    <position name="left_ankle_roll" class="avatar_ankle" joint="left_ankle_roll"/>
    <position name="right_shoulder_flex" class="avatar_shoulder" joint="right_shoulder_flex"/>
    <position name="right_shoulder_abd" class="avatar_shoulder" joint="right_shoulder_abd"/>
    <position name="right_shoulder_rot" class="avatar_shoulder" joint="right_shoulder_rot"/>
    <position name="right_elbow" class="avatar_elbow" joint="right_elbow"/>
    <position name="right_hip_flex" class="avatar_hip" joint="right_hip_flex"/>
    <position name="right_hip_abd" class="avatar_hip" joint="right_hip_abd"/>
    <position name="right_hip_rot" class="avatar_hip" joint="right_hip_rot"/>
    <position name="right_knee" class="avatar_knee" joint="right_knee"/>
    <position name="right_ankle_pitch" class="avatar_ankle" joint="right_ankle_pitch"/>
    <position name="right_ankle_roll" class="avatar_ankle" joint="right_ankle_roll"/>
  </actuator>
</mujoco>
