<!--
  arm7: a 7-DoF arm with a two-finger parallel gripper on a fixed base.

  Own frame: z up, the base sits on the plane z = 0; at qpos = 0 the arm points straight up.
  Chain: shoulder_pan (z) - shoulder_lift (y) - upper_arm_roll (z) - elbow (y) - forearm_roll (z)
         - wrist_pitch (y) - wrist_roll (z) - two slide fingers (finger_left_joint +y, finger_right_joint -y).
  Lengths: base to shoulder-lift axis 0.30 m, upper arm 0.45 m, forearm 0.40 m, wrist to "ee" 0.15 m (2.5 cm short of the fingertips);
  full reach from the shoulder-lift axis to "ee" about 1.0 m. Fingers: position actuators kp 1500 N/m
  (about 30 N each on a 5 cm object, at most 70 N, the Panda hand's continuous grasp force) behind 300 N s/m of
  joint damping, so they close at about 0.2 m/s instead of tunnelling through a thin object.

  Site "ee": the grasp point between the fingertips. Finger geoms "finger_left" / "finger_right".
  Every moving body has gravcomp="1" (the controller compensates gravity, as real arms do), so position
  actuators (kp [N m/rad] or [N/m], critically damped via dampratio) track their targets without droop.
  ctrlrange is inherited from the joint range.

  Collision: all robot geoms are in group 1 with contype=1 conaffinity=3: they collide with the scene
  (contype 1) and with a human whose geoms use contype=2 (conaffinity 0 or 1). Neighbouring links two apart are
  excluded from colliding with each other (their shells overlap at the joints by design).
-->
<mujoco model="arm7">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast"/>

  <asset>
    <material name="arm7_shell" rgba="0.86 0.87 0.89 1" reflectance="0"/>
    <material name="arm7_joint" rgba="0.20 0.22 0.26 1" reflectance="0"/>
    <material name="arm7_finger" rgba="0.15 0.15 0.16 1" reflectance="0"/>
  </asset>

  <default>
    <default class="arm7">
      <geom group="1" contype="1" conaffinity="3" condim="3" friction="1 0.005 0.0001" material="arm7_shell"/>
      <joint type="hinge" damping="1.0" armature="0.05"/>
      <position dampratio="1" inheritrange="1"/>
      <default class="arm7_big">
        <joint damping="3.0" armature="0.15"/>
        <position kp="900" forcerange="-200 200"/>
      </default>
      <default class="arm7_mid">
        <joint damping="2.0" armature="0.08"/>
        <position kp="500" forcerange="-120 120"/>
      </default>
      <default class="arm7_small">
        <joint damping="0.5" armature="0.03"/>
        <position kp="150" forcerange="-40 40"/>
      </default>
      <default class="arm7_finger">
        <joint type="slide" damping="300" armature="0.01"/>
        <geom material="arm7_finger" condim="4" friction="1.5 0.01 0.001" solimp="0.95 0.99 0.001"/>
        <position kp="1500" forcerange="-70 70"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="arm_base" childclass="arm7">
      <geom name="base_plinth" type="cylinder" pos="0 0 0.05" size="0.09 0.05" mass="6" material="arm7_joint"/>

      <body name="shoulder_link" pos="0 0 0.1" gravcomp="1">
        <joint name="shoulder_pan" class="arm7_big" axis="0 0 1" range="-2.96 2.96"/>
        <geom name="shoulder_shell" type="cylinder" fromto="0 0 0.01 0 0 0.16" size="0.065" mass="3.0"/>

        <body name="upper_arm_link" pos="0 0 0.2" gravcomp="1">
          <joint name="shoulder_lift" class="arm7_big" axis="0 1 0" range="-2.0 2.0"/>
          <geom name="shoulder_hub" type="cylinder" fromto="0 -0.06 0 0 0.06 0" size="0.055" mass="1.0"
                material="arm7_joint"/>
          <geom name="upper_arm_shell" type="capsule" fromto="0 0 0.06 0 0 0.2" size="0.05" mass="1.6"/>

          <body name="upper_arm_roll_link" pos="0 0 0.22" gravcomp="1">
            <joint name="upper_arm_roll" class="arm7_mid" axis="0 0 1" range="-2.96 2.96"/>
            <geom name="upper_arm_roll_shell" type="capsule" fromto="0 0 0.03 0 0 0.17" size="0.045" mass="1.4"/>

            <body name="forearm_link" pos="0 0 0.23" gravcomp="1">
              <joint name="elbow" class="arm7_mid" axis="0 1 0" range="-2.6 2.6"/>
              <geom name="elbow_hub" type="cylinder" fromto="0 -0.05 0 0 0.05 0" size="0.045" mass="0.7"
                    material="arm7_joint"/>
              <geom name="forearm_shell" type="capsule" fromto="0 0 0.05 0 0 0.18" size="0.04" mass="1.0"/>

              <body name="forearm_roll_link" pos="0 0 0.2" gravcomp="1">
                <joint name="forearm_roll" class="arm7_small" axis="0 0 1" range="-2.96 2.96"/>
                <geom name="forearm_roll_shell" type="capsule" fromto="0 0 0.03 0 0 0.16" size="0.035" mass="0.8"/>

                <body name="wrist_link" pos="0 0 0.2" gravcomp="1">
                  <joint name="wrist_pitch" class="arm7_small" axis="0 1 0" range="-2.0 2.0"/>
                  <geom name="wrist_hub" type="cylinder" fromto="0 -0.04 0 0 0.04 0" size="0.035" mass="0.4"
                        material="arm7_joint"/>

                  <body name="hand" pos="0 0 0.06" gravcomp="1">
                    <joint name="wrist_roll" class="arm7_small" axis="0 0 1" range="-2.96 2.96"/>
                    <geom name="palm" type="box" pos="0 0 0.025" size="0.03 0.055 0.02" mass="0.4"/>
                    <site name="ee" pos="0 0 0.09" size="0.01" rgba="1 0.3 0.1 1" group="1"/>

                    <body name="finger_left_link" pos="0 0 0.045" gravcomp="1">
                      <joint name="finger_left_joint" class="arm7_finger" axis="0 1 0" range="0 0.04"/>
                      <geom name="finger_left" class="arm7_finger" type="box" pos="0 0.012 0.035"
                            size="0.012 0.008 0.035" mass="0.05"/>
                    </body>
                    <body name="finger_right_link" pos="0 0 0.045" gravcomp="1">
                      <joint name="finger_right_joint" class="arm7_finger" axis="0 -1 0" range="0 0.04"/>
                      <geom name="finger_right" class="arm7_finger" type="box" pos="0 -0.012 0.035"
                            size="0.012 0.008 0.035" mass="0.05"/>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <contact>
    <exclude body1="arm_base" body2="upper_arm_link"/>
    <exclude body1="shoulder_link" body2="upper_arm_roll_link"/>
    <exclude body1="upper_arm_link" body2="forearm_link"/>
    <exclude body1="upper_arm_roll_link" body2="forearm_roll_link"/>
    <exclude body1="forearm_link" body2="wrist_link"/>
    <exclude body1="forearm_roll_link" body2="hand"/>
    <exclude body1="wrist_link" body2="finger_left_link"/>
    <exclude body1="wrist_link" body2="finger_right_link"/>
    <exclude body1="finger_left_link" body2="finger_right_link"/>
  </contact>

  <actuator>
    <position name="shoulder_pan" class="arm7_big" joint="shoulder_pan"/>
    <position name="shoulder_lift" class="arm7_big" joint="shoulder_lift"/>
    <position name="upper_arm_roll" class="arm7_mid" joint="upper_arm_roll"/>
    <position name="elbow" class="arm7_mid" joint="elbow"/>
    <position name="forearm_roll" class="arm7_small" joint="forearm_roll"/>
    <position name="wrist_pitch" class="arm7_small" joint="wrist_pitch"/>
    <position name="wrist_roll" class="arm7_small" joint="wrist_roll"/>
    <position name="finger_left" class="arm7_finger" joint="finger_left_joint"/>
    <position name="finger_right" class="arm7_finger" joint="finger_right_joint"/>
  </actuator>

  <keyframe>
    <!-- Elbow bent, hand forward at chest height of the base: a well-conditioned start for IK. -->
    <key name="home" qpos="0 0.5 0 1.4 0 1.0 0 0.04 0.04" ctrl="0 0.5 0 1.4 0 1.0 0 0.04 0.04"/>
  </keyframe>
</mujoco>
