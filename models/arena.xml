<!--
  Base world of apfsa-mj: sky, ground, light and an overview camera.

  apfsa_mj.world loads this as the base MjSpec and then, in code, sizes the ground and
  places the overview camera to fit the scene's bounds, adds the trees, no-fly zones and
  moving objects, and attaches models/quadrotor.xml under the prefix "uav/". The sizes
  and positions below are placeholders for a 20 x 20 m area.
-->
<mujoco model="arena">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005"/>

  <visual>
    <quality offsamples="0" shadowsize="0"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/>
    <map znear="0.01" zfar="2000"/>
    <global offwidth="640" offheight="480"/>
  </visual>

  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.72 0.92"
             rgb2="0.95 0.97 1.0" width="256" height="256"/>
    <texture name="ground_texture" type="2d" builtin="checker" mark="edge"
             rgb1="0.33 0.45 0.28" rgb2="0.29 0.40 0.25" markrgb="0.4 0.5 0.35"
             width="300" height="300"/>
    <material name="ground_material" texture="ground_texture" texrepeat="1 1"
              texuniform="true" reflectance="0"/>
    <material name="tree_material" rgba="0.42 0.30 0.18 1"/>
    <material name="nofly_material" rgba="0.95 0.15 0.1 0.25"/>
    <material name="mover_material" rgba="0.95 0.6 0.1 1"/>
  </asset>

  <worldbody>
    <light name="sun" pos="0 0 100" dir="0.3 0.2 -1" directional="true"
           diffuse="0.7 0.7 0.7" specular="0.1 0.1 0.1" castshadow="false"/>
    <geom name="ground" type="plane" size="10 10 0.1" material="ground_material"/>
    <camera name="overview" pos="10 -10 20" xyaxes="0.707 0.707 0 -0.5 0.5 0.707"
            fovy="45"/>
  </worldbody>
</mujoco>
