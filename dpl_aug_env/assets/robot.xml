<!--
  Service humanoid upper body on a fixed pedestal: torso, head with an RGB camera, a passive left
  arm and an actuated right arm of 8 revolute joints ending in a parallel two-finger gripper.

  This file is the single source of the arm's limits. Position ranges are the joints' `range`,
  torque limits their `actuatorfrcrange`; velocity and acceleration limits, which MJCF has no
  joint attribute for, are the <custom> numerics `arm_velocity_limit` and
  `arm_acceleration_limit`. `dpl_aug_env.robot.arm_limits()` reads them from here.

  Joint servo ("position controller"): per arm joint a `position` actuator (kp) and a `velocity`
  actuator (kv) driven with the setpoint (theta, theta_dot); gravity is compensated through the
  actuators (`gravcomp` on the links, `actuatorgravcomp` on the joints), so the total joint torque
  kp (theta* - theta) + kv (theta_dot* - theta_dot) + g(theta) is clamped to `actuatorfrcrange`.

  Units: metres, kilograms, radians, seconds, newtons.
-->
<mujoco model="service_humanoid">
  <custom>
    <!-- j1 .. j8: shoulder pitch, shoulder roll, upper-arm yaw, elbow, forearm yaw,
         wrist pitch, wrist yaw, wrist roll. [rad/s] and [rad/s^2]. -->
    <numeric name="arm_velocity_limit" data="2.4 2.4 3.0 3.0 3.6 4.2 4.2 4.8"/>
    <numeric name="arm_acceleration_limit" data="12 12 15 15 20 25 25 30"/>
  </custom>

  <default>
    <default class="robot">
      <geom contype="2" conaffinity="5" condim="3" friction="0.3 0.005 0.0001"
            material="robot_white" density="0"/>
      <default class="arm_joint">
        <joint type="hinge" limited="true" damping="0.5" actuatorgravcomp="true"/>
      </default>
      <default class="shell">
        <geom contype="0" conaffinity="0" material="robot_grey"/>
      </default>
      <default class="finger_pad">
        <geom type="box" contype="2" conaffinity="5" condim="4" friction="1.2 0.02 0.002"
              solref="0.004 1" solimp="0.95 0.99 0.001" material="pad_black"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="robot_white" rgba="0.92 0.92 0.94 1"/>
    <material name="robot_grey" rgba="0.35 0.37 0.42 1"/>
    <material name="robot_blue" rgba="0.20 0.42 0.75 1"/>
    <material name="pad_black" rgba="0.08 0.08 0.08 1"/>
    <material name="eye" rgba="0.05 0.05 0.08 1"/>
  </asset>

  <worldbody>
    <body name="torso" pos="0.10 0 0" childclass="robot">
      <geom name="pedestal" class="shell" type="cylinder" pos="0.0 0 0.32" size="0.14 0.32"/>
      <geom name="waist" class="shell" type="box" pos="0.02 0 0.68" size="0.10 0.14 0.05"/>
      <geom name="chest" type="box" pos="0.03 0 0.88" size="0.10 0.16 0.16" mass="12"/>
      <geom name="shoulder_bar" class="shell" type="capsule" fromto="0.05 0.18 1.0 0.05 -0.18 1.0"
            size="0.045"/>
      <geom name="neck" class="shell" type="cylinder" pos="0.05 0 1.10" size="0.035 0.05"/>
      <body name="head" pos="0.06 0 1.22">
        <geom name="head_shell" type="sphere" size="0.09" contype="0" conaffinity="0" group="3"/>
        <geom name="visor" type="box" pos="0.07 0 0.01" size="0.03 0.07 0.03" contype="0"
              conaffinity="0" material="eye" group="3"/>
        <camera name="head_camera" pos="0.10 0 0.12" fovy="70"
                xyaxes="-0.8396 -0.5433 0.0000 0.4735 -0.7318 0.4902"/>
      </body>
      <!-- Passive left arm, folded at the side (visual only). -->
      <geom name="left_upper_arm" class="shell" type="capsule" fromto="0.05 0.22 1.0 0.07 0.24 0.74"
            size="0.04"/>
      <geom name="left_forearm" class="shell" type="capsule" fromto="0.07 0.24 0.74 0.25 0.22 0.68"
            size="0.035"/>

      <!-- Right arm: 8 revolute joints, shoulder side first. Zero posture: arm hanging down. -->
      <body name="r_shoulder_pitch_link" pos="0.05 -0.22 1.0" gravcomp="1">
        <inertial pos="0 0 0" mass="0.8" diaginertia="0.0012 0.0012 0.0010"/>
        <joint name="j1_shoulder_pitch" class="arm_joint" axis="0 -1 0" range="-0.8 2.8"
               armature="0.20" actuatorfrcrange="-80 80"/>
        <geom name="r_shoulder" type="sphere" size="0.06" material="robot_blue"/>
        <body name="r_shoulder_roll_link" gravcomp="1">
          <inertial pos="0 0 -0.03" mass="0.6" diaginertia="0.0009 0.0009 0.0007"/>
          <joint name="j2_shoulder_roll" class="arm_joint" axis="-1 0 0" range="-0.6 2.4"
                 armature="0.20" actuatorfrcrange="-80 80"/>
          <body name="r_upper_arm" gravcomp="1">
            <inertial pos="0 0 -0.13" mass="1.8" diaginertia="0.0135 0.0135 0.0018"/>
            <joint name="j3_upper_arm_yaw" class="arm_joint" axis="0 0 1" range="-1.8 1.8"
                   armature="0.10" actuatorfrcrange="-40 40"/>
            <geom name="r_upper_arm_geom" type="capsule" fromto="0 0 -0.04 0 0 -0.24" size="0.045"/>
            <body name="r_elbow_link" pos="0 0 -0.28" gravcomp="1">
              <inertial pos="0 0 0" mass="0.5" diaginertia="0.0006 0.0006 0.0005"/>
              <joint name="j4_elbow" class="arm_joint" axis="0 -1 0" range="0.0 2.5"
                     armature="0.10" actuatorfrcrange="-40 40"/>
              <geom name="r_elbow" type="sphere" size="0.048" material="robot_blue"/>
              <body name="r_forearm" gravcomp="1">
                <inertial pos="0 0 -0.12" mass="1.2" diaginertia="0.0075 0.0075 0.0010"/>
                <joint name="j5_forearm_yaw" class="arm_joint" axis="0 0 1" range="-2.0 2.0"
                       armature="0.04" actuatorfrcrange="-15 15"/>
                <geom name="r_forearm_geom" type="capsule" fromto="0 0 -0.04 0 0 -0.22"
                      size="0.038"/>
                <body name="r_wrist_pitch_link" pos="0 0 -0.26" gravcomp="1">
                  <inertial pos="0 0 0" mass="0.3" diaginertia="0.0002 0.0002 0.0002"/>
                  <joint name="j6_wrist_pitch" class="arm_joint" axis="0 -1 0" range="-1.6 1.6"
                         armature="0.02" actuatorfrcrange="-10 10"/>
                  <geom name="r_wrist" type="sphere" size="0.035" material="robot_blue"/>
                  <body name="r_wrist_yaw_link" gravcomp="1">
                    <inertial pos="0 0 -0.02" mass="0.25" diaginertia="0.0002 0.0002 0.0002"/>
                    <joint name="j7_wrist_yaw" class="arm_joint" axis="-1 0 0" range="-1.0 1.0"
                           armature="0.02" actuatorfrcrange="-10 10"/>
                    <body name="r_hand" gravcomp="1">
                      <inertial pos="0 0 -0.06" mass="0.5" diaginertia="0.0006 0.0006 0.0004"/>
                      <joint name="j8_wrist_roll" class="arm_joint" axis="0 0 1" range="-2.8 2.8"
                             armature="0.01" actuatorfrcrange="-6 6"/>
                      <geom name="r_palm" type="box" pos="0 0 -0.06" size="0.028 0.07 0.025"/>
                      <geom name="r_palm_cap" class="shell" type="cylinder" pos="0 0 -0.03"
                            size="0.03 0.01"/>
                      <site name="pinch" pos="0 0 -0.135" size="0.006" rgba="1 0.2 0.2 0.6"
                            group="4"/>
                      <!-- Parallel gripper: two fingers on slide joints along the hand's y axis,
                           coupled by an equality constraint, one position actuator. -->
                      <body name="r_finger_left" pos="0 0.0045 -0.085" gravcomp="1">
                        <inertial pos="0 0.01 -0.03" mass="0.06" diaginertia="2e-5 2e-5 1e-5"/>
                        <joint name="finger_left" type="slide" axis="0 1 0" range="0 0.06"
                               damping="10" armature="0.01" solreflimit="0.004 1"/>
                        <geom name="r_finger_left_link" type="box" pos="0 0.0085 -0.024"
                              size="0.012 0.004 0.024"/>
                        <geom name="r_finger_left_pad" class="finger_pad" pos="0 0.0 -0.026"
                              size="0.012 0.0045 0.026"/>
                      </body>
                      <body name="r_finger_right" pos="0 -0.0045 -0.085" gravcomp="1">
                        <inertial pos="0 -0.01 -0.03" mass="0.06" diaginertia="2e-5 2e-5 1e-5"/>
                        <joint name="finger_right" type="slide" axis="0 -1 0" range="0 0.06"
                               damping="10" armature="0.01" solreflimit="0.004 1"/>
                        <geom name="r_finger_right_link" type="box" pos="0 -0.0085 -0.024"
                              size="0.012 0.004 0.024"/>
                        <geom name="r_finger_right_pad" class="finger_pad" pos="0 0.0 -0.026"
                              size="0.012 0.0045 0.026"/>
                      </body>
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
    <exclude body1="r_finger_left" body2="r_finger_right"/>
    <exclude body1="r_hand" body2="r_finger_left"/>
    <exclude body1="r_hand" body2="r_finger_right"/>
  </contact>

  <equality>
    <joint name="finger_coupling" joint1="finger_right" joint2="finger_left" polycoef="0 1 0 0 0"
           solref="0.005 1"/>
  </equality>

  <actuator>
    <!-- Joint servo, proportional part: force = kp (ctrl - theta). ctrl is the setpoint [rad]. -->
    <position name="j1_shoulder_pitch_p" joint="j1_shoulder_pitch" kp="900" ctrlrange="-0.8 2.8"/>
    <position name="j2_shoulder_roll_p" joint="j2_shoulder_roll" kp="900" ctrlrange="-0.6 2.4"/>
    <position name="j3_upper_arm_yaw_p" joint="j3_upper_arm_yaw" kp="450" ctrlrange="-1.8 1.8"/>
    <position name="j4_elbow_p" joint="j4_elbow" kp="450" ctrlrange="0.0 2.5"/>
    <position name="j5_forearm_yaw_p" joint="j5_forearm_yaw" kp="160" ctrlrange="-2.0 2.0"/>
    <position name="j6_wrist_pitch_p" joint="j6_wrist_pitch" kp="100" ctrlrange="-1.6 1.6"/>
    <position name="j7_wrist_yaw_p" joint="j7_wrist_yaw" kp="100" ctrlrange="-1.0 1.0"/>
    <position name="j8_wrist_roll_p" joint="j8_wrist_roll" kp="50" ctrlrange="-2.8 2.8"/>
    <!-- Joint servo, derivative part with velocity feed-forward: force = kv (ctrl - theta_dot). -->
    <velocity name="j1_shoulder_pitch_v" joint="j1_shoulder_pitch" kv="45" ctrlrange="-2.4 2.4"/>
    <velocity name="j2_shoulder_roll_v" joint="j2_shoulder_roll" kv="45" ctrlrange="-2.4 2.4"/>
    <velocity name="j3_upper_arm_yaw_v" joint="j3_upper_arm_yaw" kv="20" ctrlrange="-3.0 3.0"/>
    <velocity name="j4_elbow_v" joint="j4_elbow" kv="20" ctrlrange="-3.0 3.0"/>
    <velocity name="j5_forearm_yaw_v" joint="j5_forearm_yaw" kv="6" ctrlrange="-3.6 3.6"/>
    <velocity name="j6_wrist_pitch_v" joint="j6_wrist_pitch" kv="3" ctrlrange="-4.2 4.2"/>
    <velocity name="j7_wrist_yaw_v" joint="j7_wrist_yaw" kv="3" ctrlrange="-4.2 4.2"/>
    <velocity name="j8_wrist_roll_v" joint="j8_wrist_roll" kv="1.5" ctrlrange="-4.8 4.8"/>
    <!-- Gripper: the left finger's opening per side [m]; the right finger follows the coupling.
         A closed target on something between the pads squeezes it with up to 8 N. -->
    <position name="gripper" joint="finger_left" kp="3000" ctrlrange="0 0.06"
              forcerange="-8 8"/>
  </actuator>
</mujoco>
