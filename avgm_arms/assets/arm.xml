<!--
  One cylindrical arm (turret yaw, vertical lift, radial reach) with a suction pad.
  Local frame: x points from the arm's base toward the payload, z up. The scene builder
  (avgm_arms/envs/colift/scene.py) places N copies on a ring; nothing here depends on N.
  The arm's own weight is gravity-compensated (gravcomp), so the lift actuator's force limit
  is all the arm can apply to the payload. Force limits of the lift actuator are set from config:
  up to lift_force (20 N) upwards, at most press_force (1 N) downwards, so a pad that rests on a
  handle without lifting cannot hold the payload down (the values below are those defaults).
-->
<mujoco model="arm">
  <default>
    <default class="visual">
      <geom contype="0" conaffinity="0" group="1"/>
    </default>
    <joint damping="2" armature="0.01"/>
  </default>
  <worldbody>
    <body name="base">
      <geom name="base" class="visual" type="cylinder" size="0.06 0.02" pos="0 0 0.02" rgba="0.25 0.25 0.28 1"/>
      <body name="turret" pos="0 0 0.04" gravcomp="1">
        <joint name="yaw" type="hinge" axis="0 0 1" range="-0.6 0.6"/>
        <geom name="mast" class="visual" type="box" size="0.02 0.02 0.25" pos="0 0 0.25" rgba="0.55 0.57 0.6 1" mass="1"/>
        <body name="carriage" gravcomp="1">
          <joint name="lift" type="slide" axis="0 0 1" range="0 0.45" damping="2"/>
          <geom name="carriage" class="visual" type="box" size="0.035 0.035 0.03" pos="0 0 0.03" rgba="0.9 0.55 0.1 1" mass="0.2"/>
          <body name="boom" gravcomp="1">
            <joint name="reach" type="slide" axis="1 0 0" range="0 0.7" damping="2"/>
            <geom name="boom" class="visual" type="box" size="0.2 0.012 0.012" pos="-0.09 0 0.03" rgba="0.9 0.55 0.1 1" mass="0.1"/>
            <body name="gripper" pos="0.11 0 0" gravcomp="1">
              <geom name="wrist" class="visual" type="cylinder" size="0.008 0.015" pos="0 0 0.02" rgba="0.3 0.3 0.3 1" mass="0.05"/>
              <!-- suction pad: the only arm geom that collides; margin=gap so that adhesion acts
                   from 5 mm away without the contact pushing before it touches -->
              <geom name="pad" type="box" size="0.012 0.012 0.005" pos="0 0 0.005" rgba="0.15 0.15 0.15 1"
                    mass="0.05" friction="1.2 0.02 0.001" contype="2" conaffinity="0" margin="0.005" gap="0.005"
                    condim="4" solref="0.008 1"/>
              <site name="grip" pos="0 0 0" size="0.006" rgba="1 0 0 1"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <position name="yaw" joint="yaw" kp="40" kv="4" forcerange="-8 8" ctrlrange="-0.6 0.6"/>
    <position name="lift" joint="lift" kp="1500" kv="40" forcerange="-1 20" ctrlrange="0 0.45"/>
    <position name="reach" joint="reach" kp="600" kv="40" forcerange="-20 20" ctrlrange="0 0.7"/>
    <adhesion name="suction" body="gripper" ctrlrange="0 1" gain="200"/>
  </actuator>
</mujoco>
