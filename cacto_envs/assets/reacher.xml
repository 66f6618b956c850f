<!-- CactoReacher-v0: a two-link arm with the geometry of Gymnasium's MuJoCo Reacher, written for cacto.
     Same numbers as cacto_envs/tasks/reacher.py: link 1 (shoulder to elbow) 0.1 m, link 2 (elbow to
     fingertip) 0.11 m; each link a capsule of radius 0.01 m and length 0.1 m at density 1000 (mass
     0.0356047 kg, inertia about z at its centre 3.91757e-05 kg m^2), the fingertip a welded sphere of radius
     0.01 m (0.00418879 kg); joint armature 1 and damping 1. Inertias are explicit (not from the geoms), so the
     pictures cannot change the physics. Gravity off, no contacts, no joint limits, timestep = the task's dt
     (0.02 s). The target is a mocap marker placed by cacto_envs.mujoco_render. -->
<mujoco model="cacto_reacher">
  <compiler angle="radian" inertiafromgeom="false"/>
  <option timestep="0.02" gravity="0 0 0" integrator="Euler">
    <flag contact="disable" eulerdamp="disable"/>
  </option>
  <visual>
    <global offwidth="1280" offheight="1280"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.3 0.3 0.3" specular="0 0 0"/>
  </visual>
  <default>
    <joint type="hinge" axis="0 0 1" armature="1" damping="1" limited="false"/>
    <geom contype="0" conaffinity="0"/>
  </default>
  <worldbody>
    <light castshadow="false" directional="true" pos="0 0 1" dir="0 0 -1" diffuse="0.35 0.35 0.35" specular="0 0 0"/>
    <geom name="ground" type="plane" pos="0 0 0" size="0.4 0.4 0.01" rgba="0.9 0.9 0.9 1"/>
    <geom name="side_s" type="capsule" fromto="-.3 -.3 .01 .3 -.3 .01" size=".02" rgba="0.9 0.4 0.6 1"/>
    <geom name="side_e" type="capsule" fromto=" .3 -.3 .01 .3  .3 .01" size=".02" rgba="0.9 0.4 0.6 1"/>
    <geom name="side_n" type="capsule" fromto="-.3  .3 .01 .3  .3 .01" size=".02" rgba="0.9 0.4 0.6 1"/>
    <geom name="side_w" type="capsule" fromto="-.3 -.3 .01 -.3 .3 .01" size=".02" rgba="0.9 0.4 0.6 1"/>
    <geom name="root" type="cylinder" fromto="0 0 0 0 0 0.02" size=".011" rgba="0.9 0.4 0.6 1"/>
    <camera name="top" pos="0 0 1" projection="orthographic" fovy="0.66"/>
    <body name="body0" pos="0 0 0.01">
      <joint name="joint0"/>
      <inertial pos="0.05 0 0" mass="0.03560471674068433"
                diaginertia="1.7383479349863525e-06 3.9175660390264734e-05 3.9175660390264734e-05"/>
      <geom name="link0" type="capsule" fromto="0 0 0 0.1 0 0" size=".01" rgba="0.0 0.4 0.6 1"/>
      <body name="body1" pos="0.1 0 0">
        <joint name="joint1"/>
        <inertial pos="0.05 0 0" mass="0.03560471674068433"
                  diaginertia="1.7383479349863525e-06 3.9175660390264734e-05 3.9175660390264734e-05"/>
        <geom name="link1" type="capsule" fromto="0 0 0 0.1 0 0" size=".01" rgba="0.0 0.4 0.6 1"/>
        <body name="fingertip" pos="0.11 0 0">
          <inertial pos="0 0 0" mass="0.004188790204786391"
                    diaginertia="1.6755160819145568e-07 1.6755160819145568e-07 1.6755160819145568e-07"/>
          <geom name="fingertip" type="sphere" size=".01" rgba="0.0 0.8 0.6 1"/>
          <site name="fingertip" pos="0 0 0" size=".005"/>
        </body>
      </body>
    </body>
    <body name="target" mocap="true" pos=".1 -.1 .01">
      <geom name="target" type="sphere" size=".009" rgba="0.9 0.2 0.2 1"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="tau0" joint="joint0" ctrlrange="-25 25"/>
    <motor name="tau1" joint="joint1" ctrlrange="-25 25"/>
  </actuator>
</mujoco>
