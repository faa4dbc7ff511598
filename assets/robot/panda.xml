<!-- Franka Panda arm + parallel gripper, written for safecast from the SPEC 2 kinematics.
     Placeholder: {pos} = base position ("x y z", default "-0.66 0 0.912"). Name fixed: panda.
     Its tendon and equality sections couple the fingers (spliced into scene_base.xml).
     TCP = site panda_grip_site: centre between the finger pads, z axis out of the hand (down when the
     gripper points down); the fingers close along the hand's y axis. -->
<mujoco model="panda">
  <asset>
    <material name="panda_white" rgba="0.92 0.92 0.92 1" specular="0.4" shininess="0.4"/>
    <material name="panda_grey" rgba="0.25 0.25 0.27 1" specular="0.3"/>
    <material name="panda_black" rgba="0.08 0.08 0.08 1"/>
    <material name="panda_pad" rgba="0.12 0.12 0.12 1"/>
  </asset>
  <worldbody>
    <body name="panda" pos="{pos}" quat="1 0 0 0">
      <!-- pedestal under the base (reaches the floor when the base is at z = 0.912) -->
      <geom name="panda_pedestal" type="cylinder" size="0.09 0.456" pos="0 0 -0.456" material="panda_grey" class="robot_col"/>
      <geom name="panda_link0_g0" type="capsule" fromto="-0.04 0 0.03 0 0 0.12" size="0.07" material="panda_white" class="robot_col" mass="0.63"/>
      <body name="panda_link1" pos="0 0 0.333" gravcomp="1">
        <joint name="panda_joint1" axis="0 0 1" range="-2.8973 2.8973" armature="0.1" damping="1"/>
        <geom name="panda_link1_g0" type="capsule" fromto="0 0 -0.19 0 0 -0.06" size="0.06" material="panda_white" class="robot_col" mass="4.97"/>
        <geom name="panda_link1_g1" type="capsule" fromto="0 0 -0.06 0 -0.001 0" size="0.06" material="panda_white" class="robot_col" mass="0.01"/>
        <body name="panda_link2" quat="0.70710678 -0.70710678 0 0" gravcomp="1">
          <joint name="panda_joint2" axis="0 0 1" range="-1.7628 1.7628" armature="0.1" damping="1"/>
          <geom name="panda_link2_g0" type="capsule" fromto="0 0 -0.06 0 0 0.06" size="0.06" material="panda_white" class="robot_col" mass="0.3"/>
          <geom name="panda_link2_g1" type="capsule" fromto="0 0 0 0 -0.19 0" size="0.06" material="panda_white" class="robot_col" mass="0.346"/>
          <body name="panda_link3" pos="0 -0.316 0" quat="0.70710678 0.70710678 0 0" gravcomp="1">
            <joint name="panda_joint3" axis="0 0 1" range="-2.8973 2.8973" armature="0.1" damping="1"/>
            <geom name="panda_link3_g0" type="capsule" fromto="0 0 -0.12 0 0 0" size="0.06" material="panda_white" class="robot_col" mass="2.0"/>
            <geom name="panda_link3_g1" type="capsule" fromto="0.0825 0 -0.06 0.0825 0 0.06" size="0.055" material="panda_white" class="robot_col" mass="1.23"/>
            <body name="panda_link4" pos="0.0825 0 0" quat="0.70710678 0.70710678 0 0" gravcomp="1">
              <joint name="panda_joint4" axis="0 0 1" range="-3.0718 -0.0698" armature="0.1" damping="1"/>
              <geom name="panda_link4_g0" type="capsule" fromto="0 0 -0.06 0 0 0.06" size="0.055" material="panda_white" class="robot_col" mass="1.5"/>
              <geom name="panda_link4_g1" type="capsule" fromto="0 0 0 -0.0825 0.09 0" size="0.055" material="panda_white" class="robot_col" mass="2.09"/>
              <body name="panda_link5" pos="-0.0825 0.384 0" quat="0.70710678 -0.70710678 0 0" gravcomp="1">
                <joint name="panda_joint5" axis="0 0 1" range="-2.8973 2.8973" armature="0.1" damping="1"/>
                <geom name="panda_link5_g0" type="capsule" fromto="0 0 -0.27 0 0 -0.1" size="0.055" material="panda_white" class="robot_col" mass="0.6"/>
                <geom name="panda_link5_g1" type="capsule" fromto="0 0.075 -0.1 0 0.075 -0.02" size="0.035" material="panda_white" class="robot_col" mass="0.33"/>
                <geom name="panda_link5_g2" type="capsule" fromto="0 0 -0.05 0 0 0.05" size="0.055" material="panda_white" class="robot_col" mass="0.3"/>
                <body name="panda_link6" quat="0.70710678 0.70710678 0 0" gravcomp="1">
                  <joint name="panda_joint6" axis="0 0 1" range="-0.0175 3.7525" armature="0.1" damping="1"/>
                  <geom name="panda_link6_g0" type="capsule" fromto="0 0 -0.04 0 0 0.04" size="0.05" material="panda_white" class="robot_col" mass="1.0"/>
                  <geom name="panda_link6_g1" type="capsule" fromto="0 0 0 0.088 0 0" size="0.045" material="panda_white" class="robot_col" mass="0.67"/>
                  <body name="panda_link7" pos="0.088 0 0" quat="0.70710678 0.70710678 0 0" gravcomp="1">
                    <joint name="panda_joint7" axis="0 0 1" range="-2.8973 2.8973" armature="0.1" damping="1"/>
                    <geom name="panda_link7_g0" type="capsule" fromto="0 0 -0.04 0 0 0.075" size="0.045" material="panda_grey" class="robot_col" mass="0.735"/>
                    <body name="panda_hand" pos="0 0 0.107" quat="0.92387953 0 0 -0.38268343" gravcomp="1">
                      <geom name="panda_hand_g0" type="cylinder" size="0.04 0.008" pos="0 0 0.008" material="panda_black" class="robot_col" mass="0.1"/>
                      <geom name="panda_hand_g1" type="box" size="0.025 0.095 0.022" pos="0 0 0.036" material="panda_white" class="robot_col" mass="0.63"/>
                      <site name="panda_grip_site" pos="0 0 0.1034" size="0.004" rgba="1 0 0 0.5" group="3"/>
                      <camera name="eye_in_hand" pos="0.055 0 0.04" quat="0 1 0 0" fovy="75"/>
                      <body name="panda_leftfinger" pos="0 0 0.0584" gravcomp="1">
                        <joint name="panda_finger_joint1" type="slide" axis="0 1 0" range="0 0.04" armature="0.002" damping="150" solreflimit="0.002 1" solimplimit="0.95 0.99 0.001"/>
                        <geom name="panda_leftfinger_g0" type="box" size="0.0105 0.006 0.027" pos="0 0.010 0.027" material="panda_grey" class="robot_col" mass="0.016"/>
                        <geom name="panda_leftfinger_pad" class="pad" size="0.0085 0.002 0.009" pos="0 0.002 0.045" material="panda_pad" mass="0.004"/>
                      </body>
                      <body name="panda_rightfinger" pos="0 0 0.0584" quat="0 0 0 1" gravcomp="1">
                        <joint name="panda_finger_joint2" type="slide" axis="0 1 0" range="0 0.04" armature="0.002" damping="150" solreflimit="0.002 1" solimplimit="0.95 0.99 0.001"/>
                        <geom name="panda_rightfinger_g0" type="box" size="0.0105 0.006 0.027" pos="0 0.010 0.027" material="panda_grey" class="robot_col" mass="0.016"/>
                        <geom name="panda_rightfinger_pad" class="pad" size="0.0085 0.002 0.009" pos="0 0.002 0.045" material="panda_pad" mass="0.004"/>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <tendon>
    <fixed name="panda_split">
      <joint joint="panda_finger_joint1" coef="0.5"/>
      <joint joint="panda_finger_joint2" coef="0.5"/>
    </fixed>
  </tendon>
  <equality>
    <joint name="panda_finger_couple" joint1="panda_finger_joint1" joint2="panda_finger_joint2"
           solref="0.005 1" solimp="0.95 0.99 0.001"/>
  </equality>
  <actuator>
    <position name="panda_act1" joint="panda_joint1" kp="4500" kv="100" forcerange="-87 87" ctrlrange="-2.8973 2.8973"/>
    <position name="panda_act2" joint="panda_joint2" kp="4500" kv="100" forcerange="-87 87" ctrlrange="-1.7628 1.7628"/>
    <position name="panda_act3" joint="panda_joint3" kp="3500" kv="100" forcerange="-87 87" ctrlrange="-2.8973 2.8973"/>
    <position name="panda_act4" joint="panda_joint4" kp="3500" kv="100" forcerange="-87 87" ctrlrange="-3.0718 -0.0698"/>
    <position name="panda_act5" joint="panda_joint5" kp="2000" kv="40" forcerange="-12 12" ctrlrange="-2.8973 2.8973"/>
    <position name="panda_act6" joint="panda_joint6" kp="2000" kv="40" forcerange="-12 12" ctrlrange="-0.0175 3.7525"/>
    <position name="panda_act7" joint="panda_joint7" kp="2000" kv="40" forcerange="-12 12" ctrlrange="-2.8973 2.8973"/>
    <!-- Gripper: ctrl = commanded per-finger opening in [0, 0.04] m. Internally the target is
         1.25*ctrl - 0.01 (K = 6000 N/m on the mean opening), so ctrl 0.04 opens fully and ctrl 0 squeezes
         with the full 70 N tendon force (35 N per finger) even on a thin wall. -->
    <general name="panda_gripper" tendon="panda_split" ctrlrange="0 0.04" forcerange="-70 70"
             gainprm="7500" biastype="affine" biasprm="-60 -6000 -100"/>
  </actuator>
</mujoco>
