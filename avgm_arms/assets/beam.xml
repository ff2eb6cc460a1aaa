<!--
  The beam payload (layout: beam): a long, narrow, flat free box with one handle (a round bar across
  it) drawn on its centre line. The scene builder (avgm_arms/envs/colift/scene.py) sets the beam's
  length from the arm count (one handle per arm, one pitch apart), copies the handle along the centre line,
  removes this template, and sets the beam's mass so that min_lifters arms at their force limit can
  lift it and one fewer cannot. The sizes below are placeholders the builder overwrites (length)
  or keeps (width, thickness, handle).
-->
<mujoco model="beam">
  <worldbody>
    <body name="payload">
      <freejoint name="payload"/>
      <geom name="beam" type="box" size="0.4 0.06 0.03" pos="0 0 0.03" rgba="0.2 0.45 0.8 1"
            contype="1" conaffinity="3" friction="0.8 0.01 0.001" mass="3"/>
      <!-- a round bar across the beam (its axis along y): a pad pulls it up but cannot twist the
           beam about the bar, so the lifters' forces alone decide whether the beam stays level -->
      <geom name="handle" type="capsule" size="0.01 0.015" pos="0 0 0.07" quat="0.7071068 0.7071068 0 0"
            rgba="0.85 0.85 0.2 1" contype="1" conaffinity="3" friction="1.2 0.02 0.001" mass="0.02"/>
    </body>
  </worldbody>
</mujoco>
