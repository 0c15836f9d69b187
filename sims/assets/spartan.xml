<mujoco model="peg_and_ring_spartan">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" solver="Newton" iterations="4" ls_iterations="4"
          cone="pyramidal" jacobian="dense" integrator="implicitfast">
    <flag warmstart="enable"/>
  </option>
  <custom>
    <numeric name="max_geom_pairs" data="32"/>
  </custom>
  <visual>
    <global offwidth="720" offheight="576"/>
    <quality shadowsize="0" offsamples="0"/>
  </visual>
  <default>
    <geom friction="0.6 0.005 0.0001" solref="0.004 1" solimp="0.95 0.99 0.001"/>
  </default>
  <asset>
    <material name="table" rgba="0.55 0.50 0.45 1"/>
    <material name="board" rgba="0.92 0.92 0.88 1"/>
    <material name="metal" rgba="0.62 0.64 0.68 1"/>
    <material name="jaw" rgba="0.35 0.36 0.40 1"/>
    <material name="ring_red" rgba="0.85 0.12 0.1 1"/>
    <material name="ring_green" rgba="0.1 0.65 0.2 1"/>
    <material name="ring_blue" rgba="0.12 0.3 0.85 1"/>
    <material name="ring_yellow" rgba="0.95 0.8 0.1 1"/>
    <material name="peg_red" rgba="0.85 0.12 0.1 1"/>
    <material name="peg_green" rgba="0.1 0.65 0.2 1"/>
    <material name="peg_blue" rgba="0.12 0.3 0.85 1"/>
    <material name="peg_yellow" rgba="0.95 0.8 0.1 1"/>
    <material name="peg_black" rgba="0.08 0.08 0.08 1"/>
  </asset>
  <worldbody>
    <light name="top" pos="0 -0.05 0.6" dir="0 0.08 -1" directional="true" diffuse="0.8 0.8 0.8"/>
    <camera name="endoscope" pos="0.0000 -0.1700 0.2100" xyaxes="1.000000 -0.000000 0.000000 0.000000 0.777245 0.629198" fovy="50.0"/>
    <geom name="table" type="plane" size="0.4 0.4 0.01" contype="4" conaffinity="8" material="table"/>
    <geom name="board" type="box" size="0.09 0.06 0.0001" pos="0 0 0.0001" contype="0" conaffinity="0" material="board"/>
    <geom name="peg0" type="capsule" size="0.0025" fromto="-0.0540 0.0250 0 -0.0540 0.0250 0.0275" contype="1" conaffinity="2" material="peg_yellow"/>
    <geom name="peg1" type="capsule" size="0.0025" fromto="-0.0180 0.0250 0 -0.0180 0.0250 0.0275" contype="1" conaffinity="2" material="peg_black"/>
    <geom name="peg2" type="capsule" size="0.0025" fromto="0.0180 0.0250 0 0.0180 0.0250 0.0275" contype="1" conaffinity="2" material="peg_blue"/>
    <geom name="peg3" type="capsule" size="0.0025" fromto="0.0540 0.0250 0 0.0540 0.0250 0.0275" contype="1" conaffinity="2" material="peg_black"/>
    <geom name="peg4" type="capsule" size="0.0025" fromto="-0.0540 -0.0250 0 -0.0540 -0.0250 0.0275" contype="1" conaffinity="2" material="peg_black"/>
    <geom name="peg5" type="capsule" size="0.0025" fromto="-0.0180 -0.0250 0 -0.0180 -0.0250 0.0275" contype="1" conaffinity="2" material="peg_green"/>
    <geom name="peg6" type="capsule" size="0.0025" fromto="0.0180 -0.0250 0 0.0180 -0.0250 0.0275" contype="1" conaffinity="2" material="peg_black"/>
    <geom name="peg7" type="capsule" size="0.0025" fromto="0.0540 -0.0250 0 0.0540 -0.0250 0.0275" contype="1" conaffinity="2" material="peg_red"/>

    <body name="ring0" pos="-0.1150 0.0250 0.0015">
      <joint name="ring0" type="free" damping="1e-6"/>
      <geom name="ring0_s0" type="capsule" size="0.0015" fromto="0.008000 0.003314 0 0.003314 0.008000 0" contype="2" conaffinity="1" mass="0.00025" material="ring_red"/>
      <geom name="ring0_s1" type="capsule" size="0.0015" fromto="0.003314 0.008000 0 -0.003314 0.008000 0" contype="2" conaffinity="1" mass="0.00025" material="ring_red"/>
      <geom name="ring0_s2" type="capsule" size="0.0015" fromto="-0.003314 0.008000 0 -0.008000 0.003314 0" contype="2" conaffinity="1" mass="0.00025" material="ring_red"/>
      <geom name="ring0_s3" type="capsule" size="0.0015" fromto="-0.008000 0.003314 0 -0.008000 -0.003314 0" contype="2" conaffinity="1" mass="0.00025" material="ring_red"/>
      <geom name="ring0_s4" type="capsule" size="0.0015" fromto="-0.008000 -0.003314 0 -0.003314 -0.008000 0" contype="2" conaffinity="1" mass="0.00025" material="ring_red"/>
      <geom name="ring0_s5" type="capsule" size="0.0015" fromto="-0.003314 -0.008000 0 0.003314 -0.008000 0" contype="2" conaffinity="1" mass="0.00025" material="ring_red"/>
      <geom name="ring0_s6" type="capsule" size="0.0015" fromto="0.003314 -0.008000 0 0.008000 -0.003314 0" contype="2" conaffinity="1" mass="0.00025" material="ring_red"/>
      <geom name="ring0_s7" type="capsule" size="0.0015" fromto="0.008000 -0.003314 0 0.008000 0.003314 0" contype="2" conaffinity="1" mass="0.00025" material="ring_red"/>
      <geom name="ring0_v0" type="sphere" size="0.0015" pos="0.008000 0.003314 0" contype="8" conaffinity="4" mass="1e-6" rgba="0 0 0 0" group="3"/>
      <geom name="ring0_v1" type="sphere" size="0.0015" pos="0.003314 0.008000 0" contype="8" conaffinity="4" mass="1e-6" rgba="0 0 0 0" group="3"/>
      <geom name="ring0_v2" type="sphere" size="0.0015" pos="-0.003314 0.008000 0" contype="8" conaffinity="4" mass="1e-6" rgba="0 0 0 0" group="3"/>
      <geom name="ring0_v3" type="sphere" size="0.0015" pos="-0.008000 0.003314 0" contype="8" conaffinity="4" mass="1e-6" rgba="0 0 0 0" group="3"/>
      <geom name="ring0_v4" type="sphere" size="0.0015" pos="-0.008000 -0.003314 0" contype="8" conaffinity="4" mass="1e-6" rgba="0 0 0 0" group="3"/>
      <geom name="ring0_v5" type="sphere" size="0.0015" pos="-0.003314 -0.008000 0" contype="8" conaffinity="4" mass="1e-6" rgba="0 0 0 0" group="3"/>
      <geom name="ring0_v6" type="sphere" size="0.0015" pos="0.003314 -0.008000 0" contype="8" conaffinity="4" mass="1e-6" rgba="0 0 0 0" group="3"/>
      <geom name="ring0_v7" type="sphere" size="0.0015" pos="0.008000 -0.003314 0" contype="8" conaffinity="4" mass="1e-6" rgba="0 0 0 0" group="3"/>
      <geom name="ring0_p0" type="capsule" size="0.0015" fromto="-0.008000 -0.000000 0 0.008000 0.000000 0" contype="0" conaffinity="0" mass="1e-6" rgba="0 0 0 0" group="3"/>
      <geom name="ring0_p1" type="capsule" size="0.0015" fromto="-0.000000 -0.008000 0 0.000000 0.008000 0" contype="0" conaffinity="0" mass="1e-6" rgba="0 0 0 0" group="3"/>
    </body>
    <body name="ring1" pos="-0.1150 -0.0250 0.0015">
      <joint name="ring1" type="free" damping="1e-6"/>
      <geom name="ring1_s0" type="capsule" size="0.0015" fromto="0.008000 0.003314 0 0.003314 0.008000 0" contype="2" conaffinity="1" mass="0.00025" material="ring_green"/>
      <geom name="ring1_s1" type="capsule" size="0.0015" fromto="0.003314 0.008000 0 -0.003314 0.008000 0" contype="2" conaffinity="1" mass="0.00025" material="ring_green"/>
      <geom name="ring1_s2" type="capsule" size="0.0015" fromto="-0.003314 0.008000 0 -0.008000 0.003314 0" contype="2" conaffinity="1" mass="0.00025" material="ring_green"/>
      <geom name="ring1_s3" type="capsule" size="0.0015" fromto="-0.008000 0.003314 0 -0.008000 -0.003314 0" contype="2" conaffinity="1" mass="0.00025" material="ring_green"/>
      <geom name="ring1_s4" type="capsule" size="0.0015" fromto="-0.008000 -0.003314 0 -0.003314 -0.008000 0" contype="2" conaffinity="1" mass="0.00025" material="ring_green"/>
      <geom name="ring1_s5" type="capsule" size="0.0015" fromto="-0.003314 -0.008000 0 0.003314 -0.008000 0" contype="2" conaffinity="1" mass="0.00025" material="ring_green"/>
      <geom name="ring1_s6" type="capsule" size="0.0015" fromto="0.003314 -0.008000 0 0.008000 -0.003314 0" contype="2" conaffinity="1" mass="0.00025" material="ring_green"/>
      <geom name="ring1_s7" type="capsule" size="0.0015" fromto="0.008000 -0.003314 0 0.008000 0.003314 0" contype="2" conaffinity="1" mass="0.00025" material="ring_green"/>
      <geom name="ring1_v0" type="sphere" size="0.0015" pos="0.008000 0.003314 0" contype="8" conaffinity="4" mass="1e-6" rgba="0 0 0 0" group="3"/>
      <geom name="ring1_v1" type="sphere" size="0.0015" pos="0.003314 0.008000 0" contype="8" conaffinity="4" mass="1e-6" rgba="0 0 0 0" group="3"/>
      <geom name="ring1_v2" type="sphere" size="0.0015" pos="-0.003314 0.008000 0" contype="8" conaffinity="4" mass="1e-6" rgba="0 0 0 0" group="3"/>
      <geom name="ring1_v3" type="sphere" size="0.0015" pos="-0.008000 0.003314 0" contype="8" conaffinity="4" mass="1e-6" rgba="0 0 0 0" group="3"/>
      <geom name="ring1_v4" type="sphere" size="0.0015" pos="-0.008000 -0.003314 0" contype="8" conaffinity="4" mass="1e-6" rgba="0 0 0 0" group="3"/>
      <geom name="ring1_v5" type="sphere" size="0.0015" pos="-0.003314 -0.008000 0" contype="8" conaffinity="4" mass="1e-6" rgba="0 0 0 0" group="3"/>
      <geom name="ring1_v6" type="sphere" size="0.0015" pos="0.003314 -0.008000 0" contype="8" conaffinity="4" mass="1e-6" rgba="0 0 0 0" group="3"/>
      <geom name="ring1_v7" type="sphere" size="0.0015" pos="0.008000 -0.003314 0" contype="8" conaffinity="4" mass="1e-6" rgba="0 0 0 0" group="3"/>
      <geom name="ring1_p0" type="capsule" size="0.0015" fromto="-0.008000 -0.000000 0 0.008000 0.000000 0" contype="0" conaffinity="0" mass="1e-6" rgba="0 0 0 0" group="3"/>
      <geom name="ring1_p1" type="capsule" size="0.0015" fromto="-0.000000 -0.008000 0 0.000000 0.008000 0" contype="0" conaffinity="0" mass="1e-6" rgba="0 0 0 0" group="3"/>
    </body>
    <body name="ring2" pos="0.1150 0.0250 0.0015">
      <joint name="ring2" type="free" damping="1e-6"/>
      <geom name="ring2_s0" type="capsule" size="0.0015" fromto="0.008000 0.003314 0 0.003314 0.008000 0" contype="2" conaffinity="1" mass="0.00025" material="ring_blue"/>
      <geom name="ring2_s1" type="capsule" size="0.0015" fromto="0.003314 0.008000 0 -0.003314 0.008000 0" contype="2" conaffinity="1" mass="0.00025" material="ring_blue"/>
      <geom name="ring2_s2" type="capsule" size="0.0015" fromto="-0.003314 0.008000 0 -0.008000 0.003314 0" contype="2" conaffinity="1" mass="0.00025" material="ring_blue"/>
      <geom name="ring2_s3" type="capsule" size="0.0015" fromto="-0.008000 0.003314 0 -0.008000 -0.003314 0" contype="2" conaffinity="1" mass="0.00025" material="ring_blue"/>
      <geom name="ring2_s4" type="capsule" size="0.0015" fromto="-0.008000 -0.003314 0 -0.003314 -0.008000 0" contype="2" conaffinity="1" mass="0.00025" material="ring_blue"/>
      <geom name="ring2_s5" type="capsule" size="0.0015" fromto="-0.003314 -0.008000 0 0.003314 -0.008000 0" contype="2" conaffinity="1" mass="0.00025" material="ring_blue"/>
      <geom name="ring2_s6" type="capsule" size="0.0015" fromto="0.003314 -0.008000 0 0.008000 -0.003314 0" contype="2" conaffinity="1" mass="0.00025" material="ring_blue"/>
      <geom name="ring2_s7" type="capsule" size="0.0015" fromto="0.008000 -0.003314 0 0.008000 0.003314 0" contype="2" conaffinity="1" mass="0.00025" material="ring_blue"/>
      <geom name="ring2_v0" type="sphere" size="0.0015" pos="0.008000 0.003314 0" contype="8" conaffinity="4" mass="1e-6" rgba="0 0 0 0" group="3"/>
      <geom name="ring2_v1" type="sphere" size="0.0015" pos="0.003314 0.008000 0" contype="8" conaffinity="4" mass="1e-6" rgba="0 0 0 0" group="3"/>
      <geom name="ring2_v2" type="sphere" size="0.0015" pos="-0.003314 0.008000 0" contype="8" conaffinity="4" mass="1e-6" rgba="0 0 0 0" group="3"/>
      <geom name="ring2_v3" type="sphere" size="0.0015" pos="-0.008000 0.003314 0" contype="8" conaffinity="4" mass="1e-6" rgba="0 0 0 0" group="3"/>
      <geom name="ring2_v4" type="sphere" size="0.0015" pos="-0.008000 -0.003314 0" contype="8" conaffinity="4" mass="1e-6" rgba="0 0 0 0" group="3"/>
      <geom name="ring2_v5" type="sphere" size="0.0015" pos="-0.003314 -0.008000 0" contype="8" conaffinity="4" mass="1e-6" rgba="0 0 0 0" group="3"/>
      <geom name="ring2_v6" type="sphere" size="0.0015" pos="0.003314 -0.008000 0" contype="8" conaffinity="4" mass="1e-6" rgba="0 0 0 0" group="3"/>
      <geom name="ring2_v7" type="sphere" size="0.0015" pos="0.008000 -0.003314 0" contype="8" conaffinity="4" mass="1e-6" rgba="0 0 0 0" group="3"/>
      <geom name="ring2_p0" type="capsule" size="0.0015" fromto="-0.008000 -0.000000 0 0.008000 0.000000 0" contype="0" conaffinity="0" mass="1e-6" rgba="0 0 0 0" group="3"/>
      <geom name="ring2_p1" type="capsule" size="0.0015" fromto="-0.000000 -0.008000 0 0.000000 0.008000 0" contype="0" conaffinity="0" mass="1e-6" rgba="0 0 0 0" group="3"/>
    </body>
    <body name="ring3" pos="0.1150 -0.0250 0.0015">
      <joint name="ring3" type="free" damping="1e-6"/>
      <geom name="ring3_s0" type="capsule" size="0.0015" fromto="0.008000 0.003314 0 0.003314 0.008000 0" contype="2" conaffinity="1" mass="0.00025" material="ring_yellow"/>
      <geom name="ring3_s1" type="capsule" size="0.0015" fromto="0.003314 0.008000 0 -0.003314 0.008000 0" contype="2" conaffinity="1" mass="0.00025" material="ring_yellow"/>
      <geom name="ring3_s2" type="capsule" size="0.0015" fromto="-0.003314 0.008000 0 -0.008000 0.003314 0" contype="2" conaffinity="1" mass="0.00025" material="ring_yellow"/>
      <geom name="ring3_s3" type="capsule" size="0.0015" fromto="-0.008000 0.003314 0 -0.008000 -0.003314 0" contype="2" conaffinity="1" mass="0.00025" material="ring_yellow"/>
      <geom name="ring3_s4" type="capsule" size="0.0015" fromto="-0.008000 -0.003314 0 -0.003314 -0.008000 0" contype="2" conaffinity="1" mass="0.00025" material="ring_yellow"/>
      <geom name="ring3_s5" type="capsule" size="0.0015" fromto="-0.003314 -0.008000 0 0.003314 -0.008000 0" contype="2" conaffinity="1" mass="0.00025" material="ring_yellow"/>
      <geom name="ring3_s6" type="capsule" size="0.0015" fromto="0.003314 -0.008000 0 0.008000 -0.003314 0" contype="2" conaffinity="1" mass="0.00025" material="ring_yellow"/>
      <geom name="ring3_s7" type="capsule" size="0.0015" fromto="0.008000 -0.003314 0 0.008000 0.003314 0" contype="2" conaffinity="1" mass="0.00025" material="ring_yellow"/>
      <geom name="ring3_v0" type="sphere" size="0.0015" pos="0.008000 0.003314 0" contype="8" conaffinity="4" mass="1e-6" rgba="0 0 0 0" group="3"/>
      <geom name="ring3_v1" type="sphere" size="0.0015" pos="0.003314 0.008000 0" contype="8" conaffinity="4" mass="1e-6" rgba="0 0 0 0" group="3"/>
      <geom name="ring3_v2" type="sphere" size="0.0015" pos="-0.003314 0.008000 0" contype="8" conaffinity="4" mass="1e-6" rgba="0 0 0 0" group="3"/>
      <geom name="ring3_v3" type="sphere" size="0.0015" pos="-0.008000 0.003314 0" contype="8" conaffinity="4" mass="1e-6" rgba="0 0 0 0" group="3"/>
      <geom name="ring3_v4" type="sphere" size="0.0015" pos="-0.008000 -0.003314 0" contype="8" conaffinity="4" mass="1e-6" rgba="0 0 0 0" group="3"/>
      <geom name="ring3_v5" type="sphere" size="0.0015" pos="-0.003314 -0.008000 0" contype="8" conaffinity="4" mass="1e-6" rgba="0 0 0 0" group="3"/>
      <geom name="ring3_v6" type="sphere" size="0.0015" pos="0.003314 -0.008000 0" contype="8" conaffinity="4" mass="1e-6" rgba="0 0 0 0" group="3"/>
      <geom name="ring3_v7" type="sphere" size="0.0015" pos="0.008000 -0.003314 0" contype="8" conaffinity="4" mass="1e-6" rgba="0 0 0 0" group="3"/>
      <geom name="ring3_p0" type="capsule" size="0.0015" fromto="-0.008000 -0.000000 0 0.008000 0.000000 0" contype="0" conaffinity="0" mass="1e-6" rgba="0 0 0 0" group="3"/>
      <geom name="ring3_p1" type="capsule" size="0.0015" fromto="-0.000000 -0.008000 0 0.000000 0.008000 0" contype="0" conaffinity="0" mass="1e-6" rgba="0 0 0 0" group="3"/>
    </body>
    <body name="tip_L" mocap="true" pos="-0.0500 -0.0200 0.0500">
      <geom name="shaft_L" type="capsule" size="0.003" fromto="0 0 0.004 0 0 0.26" contype="0" conaffinity="0" material="metal"/>
      <geom name="wrist_L" type="sphere" size="0.0027" pos="0 0 0.002" contype="0" conaffinity="0" material="metal"/>
    </body>
    <body name="jaw_L0" mocap="true" pos="-0.0500 -0.0200 0.0500">
      <geom name="jaw_L0" type="capsule" size="0.0012" fromto="0 0 0 0 0 -0.008" contype="0" conaffinity="0" material="jaw"/>
    </body>
    <body name="jaw_L1" mocap="true" pos="-0.0500 -0.0200 0.0500">
      <geom name="jaw_L1" type="capsule" size="0.0012" fromto="0 0 0 0 0 -0.008" contype="0" conaffinity="0" material="jaw"/>
    </body>
    <body name="tip_R" mocap="true" pos="0.0500 -0.0200 0.0500">
      <geom name="shaft_R" type="capsule" size="0.003" fromto="0 0 0.004 0 0 0.26" contype="0" conaffinity="0" material="metal"/>
      <geom name="wrist_R" type="sphere" size="0.0027" pos="0 0 0.002" contype="0" conaffinity="0" material="metal"/>
    </body>
    <body name="jaw_R0" mocap="true" pos="0.0500 -0.0200 0.0500">
      <geom name="jaw_R0" type="capsule" size="0.0012" fromto="0 0 0 0 0 -0.008" contype="0" conaffinity="0" material="jaw"/>
    </body>
    <body name="jaw_R1" mocap="true" pos="0.0500 -0.0200 0.0500">
      <geom name="jaw_R1" type="capsule" size="0.0012" fromto="0 0 0 0 0 -0.008" contype="0" conaffinity="0" material="jaw"/>
    </body>
  </worldbody>
  <contact>
    <pair geom1="ring0_p0" geom2="ring1_p0" condim="1" solref="0.004 1.5"/>
    <pair geom1="ring0_p0" geom2="ring1_p1" condim="1" solref="0.004 1.5"/>
    <pair geom1="ring0_p1" geom2="ring1_p0" condim="1" solref="0.004 1.5"/>
    <pair geom1="ring0_p1" geom2="ring1_p1" condim="1" solref="0.004 1.5"/>
    <pair geom1="ring0_p0" geom2="ring2_p0" condim="1" solref="0.004 1.5"/>
    <pair geom1="ring0_p0" geom2="ring2_p1" condim="1" solref="0.004 1.5"/>
    <pair geom1="ring0_p1" geom2="ring2_p0" condim="1" solref="0.004 1.5"/>
    <pair geom1="ring0_p1" geom2="ring2_p1" condim="1" solref="0.004 1.5"/>
    <pair geom1="ring0_p0" geom2="ring3_p0" condim="1" solref="0.004 1.5"/>
    <pair geom1="ring0_p0" geom2="ring3_p1" condim="1" solref="0.004 1.5"/>
    <pair geom1="ring0_p1" geom2="ring3_p0" condim="1" solref="0.004 1.5"/>
    <pair geom1="ring0_p1" geom2="ring3_p1" condim="1" solref="0.004 1.5"/>
    <pair geom1="ring1_p0" geom2="ring2_p0" condim="1" solref="0.004 1.5"/>
    <pair geom1="ring1_p0" geom2="ring2_p1" condim="1" solref="0.004 1.5"/>
    <pair geom1="ring1_p1" geom2="ring2_p0" condim="1" solref="0.004 1.5"/>
    <pair geom1="ring1_p1" geom2="ring2_p1" condim="1" solref="0.004 1.5"/>
    <pair geom1="ring1_p0" geom2="ring3_p0" condim="1" solref="0.004 1.5"/>
    <pair geom1="ring1_p0" geom2="ring3_p1" condim="1" solref="0.004 1.5"/>
    <pair geom1="ring1_p1" geom2="ring3_p0" condim="1" solref="0.004 1.5"/>
    <pair geom1="ring1_p1" geom2="ring3_p1" condim="1" solref="0.004 1.5"/>
    <pair geom1="ring2_p0" geom2="ring3_p0" condim="1" solref="0.004 1.5"/>
    <pair geom1="ring2_p0" geom2="ring3_p1" condim="1" solref="0.004 1.5"/>
    <pair geom1="ring2_p1" geom2="ring3_p0" condim="1" solref="0.004 1.5"/>
    <pair geom1="ring2_p1" geom2="ring3_p1" condim="1" solref="0.004 1.5"/>
  </contact>
</mujoco>
