<!--
  diffbot: a small two-wheel differential-drive robot with a rear ball caster and an AprilTag
  on its top plate. Body frame: origin at the axle centre, x forward, y to the left, z up.

  Sizes and masses are those of a hobby-class robot of this size (a 12 V gearmotor pair,
  a 3S battery, a controller board) and are the single source for the Python side: the
  reference models read m, m_c d, I and I_w from the compiled model, never from copies.

  Motors: 12 V brushed DC gearmotor of the 37 mm, 30:1 class (e.g. Pololu 37D 30:1 12V).
  Datasheet class figures at 12 V: stall current 5.5 A, motor no-load speed 10 000 rpm.
    resistance  R_a = 12 V / 5.5 A                       = 2.18 ohm
    motorconst  K   = 12 V / (10000 * 2 pi / 60 rad/s)    = 0.01146 V s/rad (= N m/A)
    inductance  L_a = 2.0 mH (electrical time constant L_a / R_a = 0.92 ms)
    armature    J_m = 1.5e-6 kg m^2 rotor inertia; MuJoCo reflects it through gear^2
    damping     nu  = K i0 / w0 = 0.01146 * 0.2 A / 1047 rad/s = 2.2e-6 N m s/rad (no-load current 0.2 A)
    gear        30
  Wheel no-load speed: 10000 rpm / 30 = 34.9 rad/s, i.e. 1.22 m/s at R = 0.035 m.
-->
<mujoco model="diffbot">
  <compiler angle="radian" autolimits="true"/>
  <!-- RK4 at 2 ms reproduces the motor's 25 ms mechanical time constant to 0.1 %; first-order
       integrators are 4 % off at this step. -->
  <option timestep="0.002" integrator="RK4" cone="elliptic" impratio="10"/>

  <asset>
    <!-- Regenerated from the tag parameters by sim/tag.py; never edited by hand. -->
    <texture name="tag" type="2d" file="assets/tag36h11_0.png"/>
    <material name="tag" texture="tag" rgba="1 1 1 1" specular="0" shininess="0"/>
    <material name="chassis" rgba="0.25 0.3 0.35 1"/>
    <material name="tyre" rgba="0.1 0.1 0.1 1"/>
    <material name="metal" rgba="0.7 0.7 0.7 1"/>
  </asset>

  <default>
    <default class="wheel">
      <joint type="hinge" axis="0 1 0" damping="0" frictionloss="0"/>
      <!-- The tyre as seen: a 0.05 kg cylinder, 7 cm across and 2 cm wide; it carries the mass. -->
      <default class="tyre">
        <geom type="cylinder" size="0.035 0.01" zaxis="0 1 0" mass="0.05" material="tyre"
              contype="0" conaffinity="0"/>
      </default>
      <!-- The tyre as it touches: a sphere of the wheel's radius, so the floor contact is one point
           under the axle, as in the paper's rolling model (a cylinder touches at its two rim edges,
           which scrubs in turns). Rubber on a hard floor, mu = 1.0; a stiff contact (5 ms, critically
           damped) keeps rolling creep under 0.1 %. Massless: the cylinder carries the inertia. -->
      <default class="contact">
        <geom type="sphere" size="0.035" mass="0" group="3" friction="1.0 0.001 0.0001" condim="3"
              priority="1" solref="0.005 1"/>
      </default>
    </default>
    <default class="motor">
      <dcmotor ctrlrange="-12 12" gear="30" resistance="2.18" motorconst="0.01146 0.01146"
               inductance="0.002 0" armature="1.5e-6" damping="2.2e-6"/>
    </default>
  </default>

  <worldbody>
    <body name="chassis" pos="0 0 0.035">
      <freejoint name="root"/>
      <!-- Deck with the battery and the board: 1.2 kg, 0.16 x 0.12 x 0.05 m, slightly behind the axle. -->
      <geom name="deck" type="box" pos="-0.01 0 0.02" size="0.08 0.06 0.025" mass="1.2" material="chassis"/>
      <!-- The two gearmotors, 0.2 kg each, on the axle. -->
      <geom name="motor_left" type="cylinder" pos="0 0.045 0" size="0.0185 0.025" zaxis="0 1 0"
            mass="0.2" material="metal"/>
      <geom name="motor_right" type="cylinder" pos="0 -0.045 0" size="0.0185 0.025" zaxis="0 1 0"
            mass="0.2" material="metal"/>
      <!-- Top plate, 3 mm acrylic, 0.1 kg: white, carries the tag. Its side follows the tag size. -->
      <geom name="plate" type="box" pos="0 0 0.0685" size="0.09 0.09 0.0015" mass="0.1" material="tag"/>
      <!-- Rear ball caster, 0.02 kg: an ideal frictionless ball (condim 1; priority so
           the floor's friction does not apply). -->
      <geom name="caster" type="sphere" pos="-0.065 0 -0.02" size="0.015" mass="0.02"
            condim="1" priority="2" solref="0.005 1" material="metal"/>
      <site name="axle_centre" pos="0 0 0" size="0.005"/>
      <site name="plate_centre" pos="0 0 0.07" size="0.005"/>

      <body name="wheel_left" pos="0 0.08 0">
        <joint name="wheel_left" class="wheel"/>
        <geom name="tyre_left" class="tyre"/>
        <geom name="wheel_left" class="contact"/>
      </body>
      <body name="wheel_right" pos="0 -0.08 0">
        <joint name="wheel_right" class="wheel"/>
        <geom name="tyre_right" class="tyre"/>
        <geom name="wheel_right" class="contact"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <dcmotor name="motor_left" class="motor" joint="wheel_left"/>
    <dcmotor name="motor_right" class="motor" joint="wheel_right"/>
  </actuator>

  <sensor>
    <jointpos name="encoder_left" joint="wheel_left"/>
    <jointpos name="encoder_right" joint="wheel_right"/>
    <jointvel name="wheel_speed_left" joint="wheel_left"/>
    <jointvel name="wheel_speed_right" joint="wheel_right"/>
  </sensor>
</mujoco>
