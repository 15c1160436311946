# Sensor noise (Gaussian, per sample): 2 um on position, 0.1 mm/s on
# velocity, 50 kPa (0.5 % of the 10 MPa range) on each chamber pressure.
extends: ../emulated-rig.yaml
name: robustness-sensor-noise
sensors:
  position_noise_m: 2.0e-6
  velocity_noise_m_s: 1.0e-4
  pressure_noise_pa: 5.0e4
