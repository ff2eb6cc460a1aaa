<!--
  The payload: a wide, flat free drum with one handle drawn at angle 0 near its centre. The scene
  builder copies the handle to each arm's angle, removes this template, sets the drum's mass so that
  min_lifters arms at their force limit can lift it and one fewer cannot, and widens the drum where
  needed so that fewer than min_lifters arms cannot tip it over its rim either.
-->
<mujoco model="payload">
  <worldbody>
    <body name="payload">
      <freejoint name="payload"/>
      <geom name="drum" type="cylinder" size="0.20 0.03" pos="0 0 0.03" rgba="0.2 0.45 0.8 1"
            contype="1" conaffinity="3" friction="0.8 0.01 0.001" mass="3"/>
      <geom name="handle" type="box" size="0.012 0.012 0.01" pos="0.05 0 0.07" rgba="0.85 0.85 0.2 1"
            contype="1" conaffinity="3" friction="1.2 0.02 0.001" mass="0.02"/>
    </body>
  </worldbody>
</mujoco>
