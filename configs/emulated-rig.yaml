# The default: an emulated rig as a CAN loop closes it.
# 1 kHz, one cycle of command delay, quantised sensors, ±10 V valve, and the
# rig ARCNN (docs/controller.md): indirect adaptation from filtered
# prediction errors, valve-gain estimate θ̂5, RBF network at the valve input.
name: emulated-rig
loop:
  period_s: 1.0e-3
  command_delay_cycles: 1
plant:
  valve_input_limit_v: 10.0
  spool_order: none
  substeps: 2
sensors:
  position_resolution_m: 1.0e-6
  velocity_resolution_m_s: 1.0e-6
  pressure_full_scale_pa: 10.0e6
  pressure_bits: 16
controllers:
  # ARC = this ARCNN with the network removed: the comparison is the network alone.
  arc_from_arcnn: true
  arcnn:
    k1: 250.0
    k2: 400.0
    k3: 50.0
    theta_min: [60.0, -20.0, -50.0, 4.0e-12]
    theta_max: [100.0, 20.0, 50.0, 10.0e-12]
    theta_init: [60.0, 0.0, 0.0, 4.0e-12]
    adaptation: indirect
    estimator_filter_rad_s: 30.0
    estimator_force_gain: [100.0, 100.0, 100.0]
    estimator_memory_s: 5.0
    estimator_valve_gain_p0: 1.0
    estimator_leakage_p0: 1.0
    estimator_network_gain: 10.0
    estimator_network_leakage: 0.1
    valve_gain_adaptation: true
    valve_gain_init: 1.0
    valve_gain_min: 0.2
    valve_gain_max: 2.0
    valve_limit_v: 10.0
    network:
      channel: input
      # ξ = (position / 1 m, velocity / 1 m/s): the paper's workspace on [-1, 1]².
      input_scale: [1.0, 1.0]
      grid: [[-1.0, -0.333, 0.333, 1.0], [-1.0, -0.333, 0.333, 1.0]]
      width: 0.5
      initial_weight: 0.0
      # Volts at the valve input: a quarter of the ±10 V range.
      weight_min: -2.5
      weight_max: 2.5
  pid:
    kp: 200.0
    kd: 50.0
    valve_limit_v: 10.0
  velocity:
    source: measured
    bandwidth_hz: 40.0
trajectory:
  # The paper's x1d (±1 m): its own soft start 1 - exp(-0.01 t³) starts it
  # from rest; bounds 1.25 m/s and 1.61 m/s², far beyond a rig's first
  # motion (the defaults; configs/rig.yaml), so the limits are raised here.
  kind: paper
  velocity_limit_m_s: 2.0
  acceleration_limit_m_s2: 10.0
sim:
  duration_s: 20.0
  steady_start_s: 10.0
supervisor:
  # An emulated rig shares a noisy machine with its emulator: allow 20 missed
  # samples (of the loop's own cycles) before SENSOR_TIMEOUT.  A rig with its
  # sensors on the bus can use the 5 ms default.
  sensor_timeout_s: 0.02
