<!-- CactoManipulator-v0: the 3-DoF planar arm of the CACTO papers, written for cacto (not copied from any model).
     Same numbers as cacto_envs/tasks/manipulator.py: base at (-7, 0); each link 10 m, 0.5 kg, centre of mass
     at its middle, inertia 16.6667 kg m^2 about z at the centre of mass (the in-plane axes' inertias only
     satisfy MuJoCo's triangle inequality; they play no part in planar motion). Gravity off, no contacts,
     no damping or armature, timestep = the task's dt. The obstacles and the goal are drawn by
     cacto_envs.mujoco_render from the task's params (they are not part of the physics). -->
<mujoco model="cacto_manipulator">
  <compiler angle="radian" inertiafromgeom="false"/>
  <option timestep="0.05" gravity="0 0 0" integrator="Euler">
    <flag contact="disable" eulerdamp="disable"/>
  </option>
  <visual>
    <global offwidth="1280" offheight="1280"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.3 0.3 0.3" specular="0 0 0"/>
  </visual>
  <default>
    <joint type="hinge" axis="0 0 1" armature="0" damping="0" limited="false"/>
    <geom contype="0" conaffinity="0"/>
  </default>
  <worldbody>
    <light castshadow="false" directional="true" pos="0 0 50" dir="0 0 -1" diffuse="0.35 0.35 0.35" specular="0 0 0"/>
    <geom name="floor" type="plane" pos="-7 0 -2" size="40 40 0.1" rgba="0.97 0.97 0.97 1"/>
    <camera name="top" pos="-7 0 100" projection="orthographic" fovy="64"/>
    <body name="base" pos="-7 0 0">
      <geom name="base" type="cylinder" size="1.2 0.5" rgba="0.25 0.25 0.25 1"/>
      <body name="link1" pos="0 0 0">
        <joint name="q1"/>
        <inertial pos="5 0 0" mass="0.5" diaginertia="0.001 16.6667 16.6667"/>
        <geom name="link1" type="capsule" fromto="0 0 0 10 0 0" size="0.45" rgba="0.12 0.39 0.67 1"/>
        <body name="link2" pos="10 0 0">
          <joint name="q2"/>
          <inertial pos="5 0 0" mass="0.5" diaginertia="0.001 16.6667 16.6667"/>
          <geom name="joint2" type="cylinder" size="0.7 0.6" rgba="0.25 0.25 0.25 1"/>
          <geom name="link2" type="capsule" fromto="0 0 0 10 0 0" size="0.45" rgba="0.2 0.5 0.8 1"/>
          <body name="link3" pos="10 0 0">
            <joint name="q3"/>
            <inertial pos="5 0 0" mass="0.5" diaginertia="0.001 16.6667 16.6667"/>
            <geom name="joint3" type="cylinder" size="0.7 0.6" rgba="0.25 0.25 0.25 1"/>
            <geom name="link3" type="capsule" fromto="0 0 0 10 0 0" size="0.45" rgba="0.3 0.6 0.9 1"/>
            <site name="end_effector" pos="10 0 0" size="0.8" rgba="0.85 0.33 0.1 1"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="tau1" joint="q1" ctrlrange="-200 200"/>
    <motor name="tau2" joint="q2" ctrlrange="-200 200"/>
    <motor name="tau3" joint="q3" ctrlrange="-200 200"/>
  </actuator>
</mujoco>
