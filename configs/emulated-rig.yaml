# The default: an emulated rig as a CAN loop closes it.
# 1 kHz, one cycle of command delay, quantised sensors, ±10 V valve, and the
# rig ARCNN (docs/controller.md): indirect adaptation from filtered
# prediction errors (mass, friction, offset; valve gain, leakage), RBF
# network at the valve input fitted to what those leave unexplained.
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
model:
  # What the controller is told about the loop (docs/controller.md §6); the
  # emulator's true values are plant.spool_*, sensors.latency_samples and
  # loop.command_delay_cycles.
  spool_order: none
  sensor_latency_cycles: 0
  command_delay_cycles: 1
controllers:
  # ARC = this ARCNN with the network removed: the comparison is the network alone.
  arc_from_arcnn: true
  arcnn:
    k1: 100.0
    k2: 2000.0
    k3: 250.0
    # Physical and wide: B, Af, Ct >= 0; 10x the paper's nominal values above.
    theta_min: [0.0, 0.0, -500.0, 0.0]
    theta_max: [800.0, 100.0, 500.0, 7.0e-11]
    theta_init: [60.0, 5.0, 0.0, 4.0e-12]
    valve_gain_estimate: true
    valve_gain_init: 1.0
    valve_gain_min: 0.2
    valve_gain_max: 2.0
    valve_limit_v: 10.0
    force_loop_phase_margin_deg: 35.0
    adaptation: indirect
    indirect:
      filter_rad_s: 30.0
      memory_s: 5.0
      estimate_mass: true
      mass_range: [0.25, 4.0]
      mass_p0: 100.0
      force_p0: [100.0, 100.0, 100.0]
      valve_gain_p0: 1.0
      leakage_p0: 100.0
      network_gain: 10.0
      network_leakage: 0.1
      network_normalisation: 1.0
      network_dead_zone_v: 0.0
      predict: latency
      # α-β observer of the chamber pressures for the law (1 = raw measurements).
      pressure_observer_gain: 0.2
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
  # The rig PID (docs/controller.md §9), not the paper's kp = 200, kd = 50
  # (those limit-cycle at ±10 V through this loop; configs/paper.yaml keeps
  # them): velocity feed-forward A·βe·(1/V1 + 1/V2)·A / g3(balanced) =
  # 2.67 V per m/s, and the best case-1 gains whose doubles still show no
  # limit cycle (6 dB of gain margin).
  pid:
    kp: 30.0
    ki: 0.0
    kd: 10.0
    velocity_feedforward_v_per_m_s: 2.67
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
