<?xml version="1.0" encoding="UTF-8"?>
<!--
  A Refloat tune written for the report's transporter (86.5 kg with a 50 kg rider whose
  centre of mass is far above the 0.127 m wheels), not for a one-wheeled board: segctrl reads
  it with [controller] type = "refloat" (examples/refloat_transporter.toml).

  Units are the firmware's: pitch in degrees, current in amperes. The drive turns current into
  thrust through the design's [plant] terms: tau = k_t I with k_t = 1.2 N m/A (both wheels),
  F_T = tau / R, so 1 A is 1.2 / 0.127 = 9.45 N of thrust, and 1 A/deg is 541 N/rad.

  How the gains were chosen: on the linearized transporter sampled at the loop rate, the
  Angle P / Rate P pair puts the thrust loop's gain crossover near 9 rad/s (well above the
  unstable pitch pole at 3.5 rad/s) with about 56 deg of phase margin (segctrl design
  examples/refloat_transporter.toml prints the figures). The package's defaults (20 A/deg,
  0.6 A/(deg/s)), tuned for a short, light board, leave this tall rider-vehicle 16 deg.
-->
<RefloatConfig>
    <!-- Angle P: 6 A per degree of pitch error = 3250 N/rad of thrust on this drive. -->
    <kp>6</kp>
    <!-- Angle I: 0.002 A added per degree each loop; at 500 Hz that is 1 A per degree-second,
         an integral corner about ten times below crossover (it trims slopes, not balance). -->
    <ki>0.002</ki>
    <!-- Rate P: 1.2 A per deg/s of pitch rate = 650 N s/rad, the damping that gives the
         56 deg of phase margin; the firmware's range is 0 to 3. -->
    <kp2>1.2</kp2>
    <!-- I term limit: 30 A (283 N), enough to hold a 110 kg rider's vehicle on a 12 % slope by
         the integral alone; beyond it the pitch error has to carry the rest. -->
    <ki_limit>30</ki_limit>
    <!-- Loop rate: 500 Hz, a 2 ms period, a whole multiple of segctrl's 1 ms plant step (the
         firmware's default 832 Hz, its IMU's rate, is not) and within the 50-4000 Hz range. -->
    <hertz>500</hertz>
    <!-- Booster off (0 A), as the package recommends for new tunes; start angle and ramp kept
         at the package's values so a rider who turns it on gets the usual onset. -->
    <booster_angle>8</booster_angle>
    <booster_ramp>4</booster_ramp>
    <booster_current>0</booster_current>
    <brkbooster_angle>8</brkbooster_angle>
    <brkbooster_ramp>4</brkbooster_ramp>
    <brkbooster_current>0</brkbooster_current>
    <!-- Duty pushback from 70 % duty: on the slip plant's motor line the duty is
         |omega|/omega_0 + |tau|/tau_s, so on the flat (little torque) 70 % is reached near
         0.7 x 20.6 = 14.4 km/h, leaving 30 % of the voltage for the push that catches a rider. -->
    <tiltback_duty>0.7</tiltback_duty>
    <!-- Pushback angle 4 deg nose up at 3 deg/s: enough for a rider to feel and lean back,
         slow enough not to throw him. -->
    <tiltback_duty_angle>4</tiltback_duty_angle>
    <tiltback_duty_speed>3</tiltback_duty_speed>
    <!-- Speed pushback at 18 km/h, a backstop below the ~20 km/h where the motor runs out. -->
    <tiltback_speed>18</tiltback_speed>
    <!-- Back to level at 1 deg/s once the duty and speed are below their thresholds. -->
    <tiltback_return_speed>1</tiltback_return_speed>
    <!-- Not modelled by segctrl (listed in its warning): the rider-feel features. -->
    <atr_strength_up>0</atr_strength_up>
    <torquetilt_strength>0</torquetilt_strength>
</RefloatConfig>
