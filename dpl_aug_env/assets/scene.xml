<!--
  Garment pick-and-place scene: the humanoid of robot.xml in front of a front-loading washing
  machine, with a laundry basket on a stand to its right. Everything is built from primitive
  geoms: MuJoCo collides a mesh by its convex hull, so the hollow drum and the open basket are
  made of box panels.

  The garment (a flexcomp cloth) is added by dpl_aug_env.envs.scene at load time, so that its
  resolution can be chosen; see GarmentConfig.

  Collision groups (contype / conaffinity bits): 1 = static world, 2 = robot, 4 = garment.
  World geoms collide with the robot and the garment; the robot collides with the world and the
  garment; the garment collides with both but not with itself.

  Frame: x forward from the robot, y to its left, z up. Units: metres, kilograms, seconds.
-->
<mujoco model="garment_pick_place">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.0025" integrator="implicitfast" solver="Newton" cone="elliptic"
          impratio="10" iterations="50" ls_iterations="20" tolerance="1e-8" noslip_iterations="3"/>
  <size memory="64M"/>

  <visual>
    <global offwidth="640" offheight="480"/>
    <quality shadowsize="0" offsamples="0"/>
    <headlight ambient="0.45 0.45 0.45" diffuse="0.55 0.55 0.55" specular="0.1 0.1 0.1"/>
  </visual>

  <default>
    <default class="world">
      <geom contype="1" conaffinity="6" condim="3" friction="0.6 0.005 0.0001"/>
      <default class="housing">
        <geom type="box" material="housing_white"/>
      </default>
      <default class="drum">
        <geom type="box" material="drum_steel" friction="0.35 0.005 0.0001"/>
      </default>
      <default class="basket">
        <geom type="box" material="basket_blue"/>
      </default>
    </default>
  </default>

  <asset>
    <texture name="grid" type="2d" builtin="checker" width="256" height="256"
             rgb1="0.80 0.78 0.74" rgb2="0.72 0.70 0.66"/>
    <material name="floor" texture="grid" texrepeat="6 6"/>
    <material name="housing_white" rgba="0.95 0.95 0.93 1"/>
    <material name="door_grey" rgba="0.55 0.57 0.60 1"/>
    <material name="drum_steel" rgba="0.62 0.64 0.68 1" specular="0.6" shininess="0.6"/>
    <material name="basket_blue" rgba="0.30 0.55 0.80 1"/>
    <material name="wall" rgba="0.88 0.88 0.86 1"/>
  </asset>

  <include file="robot.xml"/>

  <worldbody>
    <light name="ceiling" pos="0.4 -0.3 2.6" dir="0 0 -1" diffuse="0.5 0.5 0.5" castshadow="false"/>
    <geom name="floor" class="world" type="plane" size="3 3 0.05" material="floor"/>
    <camera name="scene_camera" pos="-0.45 -1.35 1.75"
            xyaxes="0.7619 -0.6476 0.0000 0.4046 0.4760 0.7809" fovy="45"/>

    <!-- Washing machine: housing 0.60 wide, 1.05 tall, front face at x = 0.37. -->
    <body name="washing_machine">
      <geom name="housing_left" class="housing" pos="0.585 0.085 0.525" size="0.215 0.005 0.525"/>
      <geom name="housing_right" class="housing" pos="0.585 -0.525 0.525" size="0.215 0.005 0.525"/>
      <geom name="housing_top" class="housing" pos="0.585 -0.22 1.045" size="0.215 0.31 0.005"/>
      <geom name="housing_back" class="housing" pos="0.795 -0.22 0.525" size="0.005 0.31 0.525"/>
      <geom name="front_lower" class="housing" pos="0.385 -0.22 0.275" size="0.015 0.31 0.275"/>
      <geom name="front_upper" class="housing" pos="0.385 -0.22 1.0" size="0.015 0.31 0.05"/>
      <geom name="front_left" class="housing" pos="0.385 0.035 0.75" size="0.015 0.055 0.20"/>
      <geom name="front_right" class="housing" pos="0.385 -0.475 0.75" size="0.015 0.055 0.20"/>
      <geom name="control_panel" type="box" pos="0.368 -0.22 0.99" size="0.003 0.25 0.03"
            material="door_grey" contype="0" conaffinity="0"/>
      <!-- Door opening: radius 0.18, a ring of 16 boxes in front of a square cut-out. -->
      <geom name="door_ring_00" class="housing" material="door_grey" pos="0.3740 0.0150 0.7500" euler="0.0000 0 0" size="0.0060 0.0550 0.0617"/>
      <geom name="door_ring_01" class="housing" material="door_grey" pos="0.3740 -0.0029 0.8399" euler="0.3927 0 0" size="0.0060 0.0550 0.0617"/>
      <geom name="door_ring_02" class="housing" material="door_grey" pos="0.3740 -0.0538 0.9162" euler="0.7854 0 0" size="0.0060 0.0550 0.0617"/>
      <geom name="door_ring_03" class="housing" material="door_grey" pos="0.3740 -0.1301 0.9671" euler="1.1781 0 0" size="0.0060 0.0550 0.0617"/>
      <geom name="door_ring_04" class="housing" material="door_grey" pos="0.3740 -0.2200 0.9850" euler="1.5708 0 0" size="0.0060 0.0550 0.0617"/>
      <geom name="door_ring_05" class="housing" material="door_grey" pos="0.3740 -0.3099 0.9671" euler="1.9635 0 0" size="0.0060 0.0550 0.0617"/>
      <geom name="door_ring_06" class="housing" material="door_grey" pos="0.3740 -0.3862 0.9162" euler="2.3562 0 0" size="0.0060 0.0550 0.0617"/>
      <geom name="door_ring_07" class="housing" material="door_grey" pos="0.3740 -0.4371 0.8399" euler="2.7489 0 0" size="0.0060 0.0550 0.0617"/>
      <geom name="door_ring_08" class="housing" material="door_grey" pos="0.3740 -0.4550 0.7500" euler="3.1416 0 0" size="0.0060 0.0550 0.0617"/>
      <geom name="door_ring_09" class="housing" material="door_grey" pos="0.3740 -0.4371 0.6601" euler="3.5343 0 0" size="0.0060 0.0550 0.0617"/>
      <geom name="door_ring_10" class="housing" material="door_grey" pos="0.3740 -0.3862 0.5838" euler="3.9270 0 0" size="0.0060 0.0550 0.0617"/>
      <geom name="door_ring_11" class="housing" material="door_grey" pos="0.3740 -0.3099 0.5329" euler="4.3197 0 0" size="0.0060 0.0550 0.0617"/>
      <geom name="door_ring_12" class="housing" material="door_grey" pos="0.3740 -0.2200 0.5150" euler="4.7124 0 0" size="0.0060 0.0550 0.0617"/>
      <geom name="door_ring_13" class="housing" material="door_grey" pos="0.3740 -0.1301 0.5329" euler="5.1051 0 0" size="0.0060 0.0550 0.0617"/>
      <geom name="door_ring_14" class="housing" material="door_grey" pos="0.3740 -0.0538 0.5838" euler="5.4978 0 0" size="0.0060 0.0550 0.0617"/>
      <geom name="door_ring_15" class="housing" material="door_grey" pos="0.3740 -0.0029 0.6601" euler="5.8905 0 0" size="0.0060 0.0550 0.0617"/>
      <!-- Drum: inner radius 0.21, from x = 0.40 to 0.76, axis along x; 16 steel panels, 3 cm
           thick so that no cloth vertex tunnels through. -->
      <geom name="drum_panel_00" class="drum" pos="0.5800 0.0050 0.7500" euler="0.0000 0 0" size="0.1800 0.0150 0.0517"/>
      <geom name="drum_panel_01" class="drum" pos="0.5800 -0.0121 0.8361" euler="0.3927 0 0" size="0.1800 0.0150 0.0517"/>
      <geom name="drum_panel_02" class="drum" pos="0.5800 -0.0609 0.9091" euler="0.7854 0 0" size="0.1800 0.0150 0.0517"/>
      <geom name="drum_panel_03" class="drum" pos="0.5800 -0.1339 0.9579" euler="1.1781 0 0" size="0.1800 0.0150 0.0517"/>
      <geom name="drum_panel_04" class="drum" pos="0.5800 -0.2200 0.9750" euler="1.5708 0 0" size="0.1800 0.0150 0.0517"/>
      <geom name="drum_panel_05" class="drum" pos="0.5800 -0.3061 0.9579" euler="1.9635 0 0" size="0.1800 0.0150 0.0517"/>
      <geom name="drum_panel_06" class="drum" pos="0.5800 -0.3791 0.9091" euler="2.3562 0 0" size="0.1800 0.0150 0.0517"/>
      <geom name="drum_panel_07" class="drum" pos="0.5800 -0.4279 0.8361" euler="2.7489 0 0" size="0.1800 0.0150 0.0517"/>
      <geom name="drum_panel_08" class="drum" pos="0.5800 -0.4450 0.7500" euler="3.1416 0 0" size="0.1800 0.0150 0.0517"/>
      <geom name="drum_panel_09" class="drum" pos="0.5800 -0.4279 0.6639" euler="3.5343 0 0" size="0.1800 0.0150 0.0517"/>
      <geom name="drum_panel_10" class="drum" pos="0.5800 -0.3791 0.5909" euler="3.9270 0 0" size="0.1800 0.0150 0.0517"/>
      <geom name="drum_panel_11" class="drum" pos="0.5800 -0.3061 0.5421" euler="4.3197 0 0" size="0.1800 0.0150 0.0517"/>
      <geom name="drum_panel_12" class="drum" pos="0.5800 -0.2200 0.5250" euler="4.7124 0 0" size="0.1800 0.0150 0.0517"/>
      <geom name="drum_panel_13" class="drum" pos="0.5800 -0.1339 0.5421" euler="5.1051 0 0" size="0.1800 0.0150 0.0517"/>
      <geom name="drum_panel_14" class="drum" pos="0.5800 -0.0609 0.5909" euler="5.4978 0 0" size="0.1800 0.0150 0.0517"/>
      <geom name="drum_panel_15" class="drum" pos="0.5800 -0.0121 0.6639" euler="5.8905 0 0" size="0.1800 0.0150 0.0517"/>
      <geom name="drum_back" class="drum" type="cylinder" pos="0.765 -0.22 0.75" euler="0 1.5708 0"
            size="0.22 0.005"/>
    </body>

    <!-- Laundry basket on a stand, to the robot's right: inner 0.44 x 0.36, walls 0.18 high. -->
    <body name="basket" pos="0.13 -0.62 0">
      <geom name="basket_stand" class="housing" pos="0 0 0.19" size="0.23 0.19 0.19"
            material="door_grey"/>
      <geom name="basket_floor" class="basket" pos="0 0 0.385" size="0.23 0.19 0.005"/>
      <geom name="basket_wall_front" class="basket" pos="0.225 0 0.48" size="0.005 0.19 0.09"/>
      <geom name="basket_wall_back" class="basket" pos="-0.225 0 0.48" size="0.005 0.19 0.09"/>
      <geom name="basket_wall_left" class="basket" pos="0 0.185 0.48" size="0.23 0.005 0.09"/>
      <geom name="basket_wall_right" class="basket" pos="0 -0.185 0.48" size="0.23 0.005 0.09"/>
      <site name="basket_centre" pos="0 0 0.39" size="0.01" group="4"/>
    </body>
  </worldbody>
</mujoco>
