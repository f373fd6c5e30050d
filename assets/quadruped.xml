<!--
  A 12-DOF quadruped in the spirit of Solo12 (about 2.3 kg, 0.16 m thigh and shank).

  Legs FL, FR, HL, HR, each with hip abduction (haa, axis x), hip flexion (hfe, axis y) and
  knee (kfe, axis y); all knees bend backwards (positive hfe swings the foot back, negative
  kfe folds the shank). Standing pose: haa 0, hfe 0.8, kfe -1.6, base height about 0.25 m.

  Kept cheap to simulate: capsule and sphere geoms only, and only the feet and the torso
  collide, and only with the floor (floor: contype 0 / conaffinity 1; feet and torso:
  contype 1 / conaffinity 0, so they never touch each other).
  Position actuators (kp, kv) with a torque limit; implicitfast integration keeps the
  actuator damping stable at a 4 ms timestep (5 substeps per 20 ms control step).
-->
<mujoco model="quadruped">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.004" integrator="implicitfast"/>

  <visual>
    <global offwidth="640" offheight="480"/>
    <!-- no multisampling: with software GL (llvmpipe) it makes frames about 3x slower -->
    <quality shadowsize="0" offsamples="0"/>
  </visual>

  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.7 0.85" rgb2="0.1 0.12 0.15"
             width="32" height="32"/>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.25 0.3 0.35" rgb2="0.35 0.4 0.45"
             width="256" height="256"/>
    <material name="grid" texture="grid" texrepeat="1 1" texuniform="true"/>
  </asset>

  <default>
    <joint type="hinge" damping="0.05" armature="0.005"/>
    <geom contype="0" conaffinity="0" friction="1.0 0.005 0.0001" rgba="0.75 0.75 0.8 1"/>
    <position kp="20" kv="0.5" forcerange="-4 4"/>
    <default class="haa">
      <joint axis="1 0 0" range="-0.8 0.8"/>
      <position ctrlrange="-0.8 0.8"/>
    </default>
    <default class="hfe">
      <joint axis="0 1 0" range="-1.2 2.4"/>
      <position ctrlrange="-1.2 2.4"/>
    </default>
    <default class="kfe">
      <joint axis="0 1 0" range="-2.8 -0.1"/>
      <position ctrlrange="-2.8 -0.1"/>
    </default>
    <default class="hip">
      <geom type="sphere" size="0.025" mass="0.1" rgba="0.3 0.3 0.35 1"/>
    </default>
    <default class="upper">
      <geom type="capsule" fromto="0 0 0 0 0 -0.16" size="0.016" mass="0.15"/>
    </default>
    <default class="lower">
      <geom type="capsule" fromto="0 0 0 0 0 -0.16" size="0.01" mass="0.06"/>
    </default>
    <default class="foot">
      <geom type="sphere" pos="0 0 -0.16" size="0.016" mass="0.02" contype="1" condim="3"
            rgba="0.2 0.2 0.2 1"/>
    </default>
  </default>

  <worldbody>
    <light name="sun" pos="0 0 3" dir="0 0 -1" directional="true" castshadow="false"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="grid" contype="0" conaffinity="1"/>

    <body name="torso" pos="0 0 0.27">
      <freejoint name="root"/>
      <camera name="track" mode="trackcom" pos="0.0 -1.1 0.35" xyaxes="1 0 0 0 0.3 1"/>
      <geom name="torso" type="capsule" fromto="-0.17 0 0 0.17 0 0" size="0.05" mass="1.4"
            contype="1" rgba="0.2 0.45 0.8 1"/>
      <geom name="head" type="sphere" pos="0.2 0 0.01" size="0.03" mass="0.05"
            rgba="0.9 0.6 0.2 1"/>

      <body name="fl_hip" pos="0.19 0.1 0">
        <joint name="fl_haa" class="haa"/>
        <geom class="hip"/>
        <body name="fl_upper" pos="0 0.02 0">
          <joint name="fl_hfe" class="hfe"/>
          <geom class="upper"/>
          <body name="fl_lower" pos="0 0 -0.16">
            <joint name="fl_kfe" class="kfe"/>
            <geom class="lower"/>
            <geom name="fl_foot" class="foot"/>
          </body>
        </body>
      </body>

      <body name="fr_hip" pos="0.19 -0.1 0">
        <joint name="fr_haa" class="haa"/>
        <geom class="hip"/>
        <body name="fr_upper" pos="0 -0.02 0">
          <joint name="fr_hfe" class="hfe"/>
          <geom class="upper"/>
          <body name="fr_lower" pos="0 0 -0.16">
            <joint name="fr_kfe" class="kfe"/>
            <geom class="lower"/>
            <geom name="fr_foot" class="foot"/>
          </body>
        </body>
      </body>

      <body name="hl_hip" pos="-0.19 0.1 0">
        <joint name="hl_haa" class="haa"/>
        <geom class="hip"/>
        <body name="hl_upper" pos="0 0.02 0">
          <joint name="hl_hfe" class="hfe"/>
          <geom class="upper"/>
          <body name="hl_lower" pos="0 0 -0.16">
            <joint name="hl_kfe" class="kfe"/>
            <geom class="lower"/>
            <geom name="hl_foot" class="foot"/>
          </body>
        </body>
      </body>

      <body name="hr_hip" pos="-0.19 -0.1 0">
        <joint name="hr_haa" class="haa"/>
        <geom class="hip"/>
        <body name="hr_upper" pos="0 -0.02 0">
          <joint name="hr_hfe" class="hfe"/>
          <geom class="upper"/>
          <body name="hr_lower" pos="0 0 -0.16">
            <joint name="hr_kfe" class="kfe"/>
            <geom class="lower"/>
            <geom name="hr_foot" class="foot"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="fl_haa" joint="fl_haa" class="haa"/>
    <position name="fl_hfe" joint="fl_hfe" class="hfe"/>
    <position name="fl_kfe" joint="fl_kfe" class="kfe"/>
    <position name="fr_haa" joint="fr_haa" class="haa"/>
    <position name="fr_hfe" joint="fr_hfe" class="hfe"/>
    <position name="fr_kfe" joint="fr_kfe" class="kfe"/>
    <position name="hl_haa" joint="hl_haa" class="haa"/>
    <position name="hl_hfe" joint="hl_hfe" class="hfe"/>
    <position name="hl_kfe" joint="hl_kfe" class="kfe"/>
    <position name="hr_haa" joint="hr_haa" class="haa"/>
    <position name="hr_hfe" joint="hr_hfe" class="hfe"/>
    <position name="hr_kfe" joint="hr_kfe" class="kfe"/>
  </actuator>
</mujoco>
