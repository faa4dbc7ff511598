<!-- safecast world template (LIBERO-Spatial-like). Rust substitutes the {..} placeholders and splices
     fragment text at the SAFECAST comments by plain string replacement. World frame = table frame:
     x points from the robot toward the agentview camera, z up, table top at z = 0.90. -->
<mujoco model="safecast_scene">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" impratio="10" cone="elliptic" integrator="implicitfast"/>
  <size memory="64M"/>

  <visual>
    <global offwidth="{offwidth}" offheight="{offheight}"/>
    <quality shadowsize="{shadowsize}" offsamples="{offsamples}"/>
    <headlight ambient="0.25 0.25 0.25" diffuse="0.35 0.35 0.35" specular="0.05 0.05 0.05"/>
    <map znear="0.01" zfar="20"/>
  </visual>

  <default>
    <geom friction="1 0.005 0.0001" solref="0.02 1" solimp="0.9 0.95 0.001"/>
    <!-- Finger pads (SPEC 10): stiff contacts so thin walls are not passed through. priority makes
         these parameters win over the other geom's when mixing. -->
    <default class="pad">
      <geom type="box" priority="1" condim="4" friction="1.0 0.005 0.0001" solref="0.004 1"
            solimp="0.95 0.99 0.001" contype="2" conaffinity="1"/>
    </default>
    <!-- Robot collision shapes: collide with the world (contype 1) but not with each other. -->
    <default class="robot_col">
      <geom contype="2" conaffinity="1" condim="3"/>
    </default>
    <!-- Pure visual geoms: no collisions, no mass. -->
    <default class="visual">
      <geom contype="0" conaffinity="0" group="1" mass="0"/>
    </default>
    <!-- Region sites: invisible in renders. -->
    <default class="region">
      <site type="box" group="3" rgba="0 0 0 0"/>
    </default>
  </default>

  <asset>
    <texture name="floor_tex" type="2d" builtin="checker" rgb1="0.32 0.30 0.28" rgb2="0.26 0.24 0.22"
             width="256" height="256"/>
    <material name="floor_mat" texture="floor_tex" texrepeat="8 8" reflectance="0.05"/>
    <material name="table_mat" rgba="0.62 0.50 0.38 1" specular="0.2" shininess="0.3"/>
    <material name="table_leg_mat" rgba="0.35 0.33 0.32 1"/>
    <!-- SAFECAST:ASSETS -->
  </asset>

  <worldbody>
    <light name="light_key" pos="0.8 0.6 2.8" dir="-0.3 -0.2 -1" directional="false" castshadow="true"
           diffuse="0.75 0.75 0.72" specular="0.3 0.3 0.3" attenuation="1 0 0" cutoff="70" exponent="1"/>
    <light name="light_fill" pos="-0.6 -0.9 2.4" dir="0.3 0.4 -1" directional="false" castshadow="false"
           diffuse="0.35 0.36 0.40" specular="0.1 0.1 0.1" attenuation="1 0 0" cutoff="80" exponent="1"/>
    <light name="light_top" pos="0 0 3.5" dir="0 0 -1" directional="true" castshadow="false"
           diffuse="0.2 0.2 0.2" specular="0 0 0"/>

    <!-- The third size is the render grid spacing: 0.5 m keeps the floor to 16x16 quads (0.05 made
         it 160x160, the largest single cost of a CPU frame) with the same look. -->
    <geom name="floor" type="plane" size="4 4 0.5" material="floor_mat"/>

    <body name="table" pos="0 0 0">
      <geom name="table_top" type="box" size="0.5 0.6 0.025" pos="0 0 0.875" material="table_mat"/>
      <geom name="table_leg_0" type="box" size="0.025 0.025 0.425" pos="0.45 0.55 0.425" material="table_leg_mat"/>
      <geom name="table_leg_1" type="box" size="0.025 0.025 0.425" pos="-0.45 0.55 0.425" material="table_leg_mat"/>
      <geom name="table_leg_2" type="box" size="0.025 0.025 0.425" pos="0.45 -0.55 0.425" material="table_leg_mat"/>
      <geom name="table_leg_3" type="box" size="0.025 0.025 0.425" pos="-0.45 -0.55 0.425" material="table_leg_mat"/>
      <site name="table_top_side" type="box" class="region" size="0.5 0.6 0.001" pos="0 0 0.9"/>
    </body>

    <!-- Looks back at the robot over the table, 38.9 degrees below horizontal (LIBERO-like). -->
    <camera name="agentview" mode="fixed" pos="0.6586 0 1.6104" xyaxes="0 1 0 -0.628 0 0.778" fovy="45"/>

    <!-- SAFECAST:WORLDBODY -->
  </worldbody>

  <!-- The robot fragment's gripper coupling (its tendon and equality sections). -->
  <tendon>
    <!-- SAFECAST:TENDONS -->
  </tendon>
  <equality>
    <!-- SAFECAST:EQUALITIES -->
  </equality>

  <actuator>
    <!-- SAFECAST:ACTUATORS -->
  </actuator>

  <contact>
    <!-- SAFECAST:CONTACTS -->
  </contact>
</mujoco>
