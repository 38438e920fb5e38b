<mujoco model="legged6">
  <compiler angle="degree" autolimits="true"/>
  <option timestep="0.01" solver="Newton" iterations="1" ls_iterations="4">
    <flag eulerdamp="disable"/>
  </option>
  <default>
    <joint type="hinge" armature="1" damping="1"/>
    <geom contype="0" conaffinity="0" condim="3" density="5" friction="1 0.5 0.5" rgba="0.7 0.5 0.3 1"/>
    <motor ctrlrange="-1 1" gear="30"/>
  </default>
  <worldbody>
    <light directional="true" pos="0 0 3" dir="0 0 -1"/>
    <geom name="floor" type="plane" size="0 0 0.05" conaffinity="1" rgba="0.8 0.9 0.8 1"/>
    <body name="seg0" pos="0 0 0.45">
      <freejoint name="root"/>
      <geom name="seg0_geom" type="sphere" pos="0 0 0" size="0.15"/>
      <site name="seg0" pos="0 0 0"/>
      <body name="leg0_j0_body" pos="0 0.15 0">
        <joint name="leg0_j0" axis="0 0 1" range="-30 30"/>
        <geom name="leg0_j0_geom" type="capsule" fromto="0 0 0 0 0.25 0" size="0.05"/>
        <body name="leg0_j1_body" pos="0 0.25 0">
          <joint name="leg0_j1" axis="-1 0 0" range="-30 30"/>
          <geom name="leg0_j1_geom" type="capsule" fromto="0 0 0 0 0.15 -0.35" size="0.05"/>
          <geom name="foot0" type="sphere" pos="0 0.15 -0.35" size="0.05" contype="1"/>
        </body>
      </body>
      <body name="leg1_j0_body" pos="0 -0.15 0">
        <joint name="leg1_j0" axis="0 0 -1" range="-30 30"/>
        <geom name="leg1_j0_geom" type="capsule" fromto="0 0 0 0 -0.25 0" size="0.05"/>
        <body name="leg1_j1_body" pos="0 -0.25 0">
          <joint name="leg1_j1" axis="1 0 0" range="-30 30"/>
          <geom name="leg1_j1_geom" type="capsule" fromto="0 0 0 0 -0.15 -0.35" size="0.05"/>
          <geom name="foot1" type="sphere" pos="0 -0.15 -0.35" size="0.05" contype="1"/>
        </body>
      </body>
      <geom name="seg1_geom" type="sphere" pos="-0.4 0 0" size="0.15"/>
      <site name="seg1" pos="-0.4 0 0"/>
      <body name="leg2_j0_body" pos="-0.4 0.15 0">
        <joint name="leg2_j0" axis="0 0 1" range="-30 30"/>
        <geom name="leg2_j0_geom" type="capsule" fromto="0 0 0 0 0.25 0" size="0.05"/>
        <body name="leg2_j1_body" pos="0 0.25 0">
          <joint name="leg2_j1" axis="-1 0 0" range="-30 30"/>
          <geom name="leg2_j1_geom" type="capsule" fromto="0 0 0 0 0.15 -0.35" size="0.05"/>
          <geom name="foot2" type="sphere" pos="0 0.15 -0.35" size="0.05" contype="1"/>
        </body>
      </body>
      <body name="leg3_j0_body" pos="-0.4 -0.15 0">
        <joint name="leg3_j0" axis="0 0 -1" range="-30 30"/>
        <geom name="leg3_j0_geom" type="capsule" fromto="0 0 0 0 -0.25 0" size="0.05"/>
        <body name="leg3_j1_body" pos="0 -0.25 0">
          <joint name="leg3_j1" axis="1 0 0" range="-30 30"/>
          <geom name="leg3_j1_geom" type="capsule" fromto="0 0 0 0 -0.15 -0.35" size="0.05"/>
          <geom name="foot3" type="sphere" pos="0 -0.15 -0.35" size="0.05" contype="1"/>
        </body>
      </body>
      <geom name="seg2_geom" type="sphere" pos="-0.8 0 0" size="0.15"/>
      <site name="seg2" pos="-0.8 0 0"/>
      <body name="leg4_j0_body" pos="-0.8 0.15 0">
        <joint name="leg4_j0" axis="0 0 1" range="-30 30"/>
        <geom name="leg4_j0_geom" type="capsule" fromto="0 0 0 0 0.25 0" size="0.05"/>
        <body name="leg4_j1_body" pos="0 0.25 0">
          <joint name="leg4_j1" axis="-1 0 0" range="-30 30"/>
          <geom name="leg4_j1_geom" type="capsule" fromto="0 0 0 0 0.15 -0.35" size="0.05"/>
          <geom name="foot4" type="sphere" pos="0 0.15 -0.35" size="0.05" contype="1"/>
        </body>
      </body>
      <body name="leg5_j0_body" pos="-0.8 -0.15 0">
        <joint name="leg5_j0" axis="0 0 -1" range="-30 30"/>
        <geom name="leg5_j0_geom" type="capsule" fromto="0 0 0 0 -0.25 0" size="0.05"/>
        <body name="leg5_j1_body" pos="0 -0.25 0">
          <joint name="leg5_j1" axis="1 0 0" range="-30 30"/>
          <geom name="leg5_j1_geom" type="capsule" fromto="0 0 0 0 -0.15 -0.35" size="0.05"/>
          <geom name="foot5" type="sphere" pos="0 -0.15 -0.35" size="0.05" contype="1"/>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="leg0_j0" joint="leg0_j0"/>
    <motor name="leg0_j1" joint="leg0_j1"/>
    <motor name="leg1_j0" joint="leg1_j0"/>
    <motor name="leg1_j1" joint="leg1_j1"/>
    <motor name="leg2_j0" joint="leg2_j0"/>
    <motor name="leg2_j1" joint="leg2_j1"/>
    <motor name="leg3_j0" joint="leg3_j0"/>
    <motor name="leg3_j1" joint="leg3_j1"/>
    <motor name="leg4_j0" joint="leg4_j0"/>
    <motor name="leg4_j1" joint="leg4_j1"/>
    <motor name="leg5_j0" joint="leg5_j0"/>
    <motor name="leg5_j1" joint="leg5_j1"/>
  </actuator>
</mujoco>
