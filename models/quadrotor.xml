<!--
  X-frame quadrotor for apfsa-mj.

  This file is the single source of the vehicle's physical parameters; code reads them
  from the compiled model (apfsa_mj.simulation.VehicleParams), never from literals.
  Numbers follow MuJoCo Menagerie's Skydio X2:

    mass            1.325 kg (one rigid body, explicit <inertial>)
    inertia         diag(0.0175, 0.0175, 0.0350) kg m^2 about the centre of mass, which is
                    the body origin: four 0.25 kg motor pods at the rotor positions plus a
                    0.325 kg 0.16 x 0.12 x 0.06 m central box
    arm length      0.1838 m from the centre to each rotor axis (rotors at x, y = +-0.13 m,
                    z = 0.02 m), X configuration: front rotors at +x
    motors          thrust 0 .. 13 N each along the body z axis (thrust-to-weight 4.0),
                    reaction yaw moment 0.0201 N m per N of thrust; the front-left and
                    rear-right rotors spin so that their reaction is +z, the other two -z
    hover           ctrl = m g / 4 = 3.2495625 N per motor (keyframe "hover")
    motor lag       none here: the thrust follows ctrl at once. A flight may ask for a
                    first-order lag (apfsa_mj.sim.vehicle.with_motor_lag adds actuator
                    dynamics dyntype="filterexact", dynprm = tau, unknown to the
                    controller); X2-class motors: tau about 0.05 s (20 to 80 ms)
    collision       a central box and four rotor-guard cylinders, all inside a sphere of
                    radius 0.29 m about the origin (the scene's uav_radius is 0.3 m)

  Collision geoms are group 3 and hidden in renderings; visual geoms are group 2 with
  contype = conaffinity = 0. Sites are group 5.
-->
<mujoco model="quadrotor">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005"/>

  <default>
    <default class="quadrotor">
      <geom mass="0"/>
      <motor ctrlrange="0 13"/>
      <site group="5" size="0.01"/>
      <default class="visual">
        <geom group="2" contype="0" conaffinity="0" rgba="0.15 0.15 0.18 1"/>
        <default class="visual_prop">
          <geom type="cylinder" size="0.09 0.003" rgba="0.85 0.85 0.9 0.5"/>
        </default>
        <default class="visual_arm">
          <geom type="capsule" size="0.008" rgba="0.2 0.2 0.22 1"/>
        </default>
      </default>
      <default class="collision">
        <geom group="3" rgba="0.9 0.3 0.3 0.4"/>
        <default class="collision_guard">
          <geom type="cylinder" size="0.1 0.012"/>
        </default>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="uav" pos="0 0 0.5" childclass="quadrotor">
      <freejoint name="uav_root"/>
      <inertial pos="0 0 0" mass="1.325" diaginertia="0.0175 0.0175 0.0350"/>
      <site name="imu" pos="0 0 0"/>

      <!-- collision geometry (bounding radius 0.286 m) -->
      <geom name="body_collision" class="collision" type="box" size="0.08 0.06 0.03"/>
      <geom name="guard_fl_collision" class="collision_guard" pos="0.13 0.13 0.02"/>
      <geom name="guard_fr_collision" class="collision_guard" pos="0.13 -0.13 0.02"/>
      <geom name="guard_rl_collision" class="collision_guard" pos="-0.13 0.13 0.02"/>
      <geom name="guard_rr_collision" class="collision_guard" pos="-0.13 -0.13 0.02"/>

      <!-- visual geometry -->
      <geom name="body_visual" class="visual" type="box" size="0.08 0.06 0.03"/>
      <geom name="nose_visual" class="visual" type="sphere" size="0.02" pos="0.08 0 0.0"
            rgba="0.9 0.2 0.1 1"/>
      <geom name="arm_fl_visual" class="visual_arm" fromto="0 0 0.01 0.13 0.13 0.01"/>
      <geom name="arm_fr_visual" class="visual_arm" fromto="0 0 0.01 0.13 -0.13 0.01"/>
      <geom name="arm_rl_visual" class="visual_arm" fromto="0 0 0.01 -0.13 0.13 0.01"/>
      <geom name="arm_rr_visual" class="visual_arm" fromto="0 0 0.01 -0.13 -0.13 0.01"/>
      <geom name="prop_fl_visual" class="visual_prop" pos="0.13 0.13 0.03"/>
      <geom name="prop_fr_visual" class="visual_prop" pos="0.13 -0.13 0.03"/>
      <geom name="prop_rl_visual" class="visual_prop" pos="-0.13 0.13 0.03"/>
      <geom name="prop_rr_visual" class="visual_prop" pos="-0.13 -0.13 0.03"/>

      <!-- thrust points: thrust acts along each site's z axis -->
      <site name="rotor_fl" pos="0.13 0.13 0.02"/>
      <site name="rotor_fr" pos="0.13 -0.13 0.02"/>
      <site name="rotor_rl" pos="-0.13 0.13 0.02"/>
      <site name="rotor_rr" pos="-0.13 -0.13 0.02"/>
    </body>
  </worldbody>

  <actuator>
    <!-- gear = (force direction, reaction torque per N of thrust) in the site frame -->
    <motor name="motor_fl" class="quadrotor" site="rotor_fl" gear="0 0 1 0 0 0.0201"/>
    <motor name="motor_fr" class="quadrotor" site="rotor_fr" gear="0 0 1 0 0 -0.0201"/>
    <motor name="motor_rl" class="quadrotor" site="rotor_rl" gear="0 0 1 0 0 -0.0201"/>
    <motor name="motor_rr" class="quadrotor" site="rotor_rr" gear="0 0 1 0 0 0.0201"/>
  </actuator>

  <sensor>
    <gyro name="gyro" site="imu"/>
    <accelerometer name="accelerometer" site="imu"/>
    <framequat name="orientation" objtype="site" objname="imu"/>
  </sensor>

  <keyframe>
    <key name="hover" qpos="0 0 0.5 1 0 0 0" ctrl="3.2495625 3.2495625 3.2495625 3.2495625"/>
  </keyframe>
</mujoco>
