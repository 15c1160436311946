# A realistic rig: everything a little off at once.  Mass +30 %, friction
# 2 x viscous and 1.5 x Coulomb, leakage 2 x, oil 0.8 x as stiff, supply
# 10 % low, an 80 Hz second-order spool (told 70 Hz / 0.8: the data sheet
# is not the valve), sensor noise, one period of sensor latency (told).
extends: ../emulated-rig.yaml
name: robustness-realistic-rig
plant:
  mass_kg: 52.0
  viscous_damping_n_s_m: 160.0
  coulomb_friction_n: 15.0
  leakage_m5_n_s: 1.4e-11
  bulk_modulus_pa: 1.6e8
  supply_pressure_pa: 6.3e6
  spool_order: second
  spool_bandwidth_hz: 80.0
  spool_damping: 0.7
sensors:
  position_noise_m: 2.0e-6
  velocity_noise_m_s: 1.0e-4
  pressure_noise_pa: 5.0e4
  latency_samples: 1
model:
  spool_order: second
  spool_bandwidth_hz: 70.0
  spool_damping: 0.8
  sensor_latency_cycles: 1
