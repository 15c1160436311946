# Template for a real rig: the controller daemon (`arcnn-hil control`) on
# SocketCAN can0, 1 kHz, the rig ARCNN (docs/controller.md), a ±10 V valve
# and a small first motion.  Copy it (systemd/README.md: /etc/arcnn-hil/RIG.yaml)
# and go through every line marked SET before the first closed-loop run:
#
#   arcnn-hil check-config --config /etc/arcnn-hil/rig1.yaml
#
# It never arms by itself (supervisor.auto_enable: false): arm with SIGUSR2
# once the axis is at rest and the sensors are valid, reset a fault with
# SIGUSR1 (README, "Safety supervisor").
#
# For an emulated rig on vcan0 (`arcnn-hil plant` + `control` under systemd)
# the same file works with bus.channel: vcan0; the plant section below is
# then the emulated axis (the controller ignores it).
name: rig
loop:
  period_s: 1.0e-3
  command_delay_cycles: 1
bus:
  interface: socketcan
  # SET: the rig's interface.  Its bit rate belongs to the kernel
  # (`ip link set can0 type can bitrate 1000000`); bitrate here is what the
  # bus-load check assumes and must match it.
  channel: can0
  bitrate: 1000000
  bus_load_limit_pct: 60.0
model:
  # SET: what the controller knows of the axis.  These are the paper's
  # (spec §1); a rig's cylinder, load, valve and supply differ.
  mass_kg: 40.0
  area1_m2: 2.0e-4
  area2_m2: 2.0e-4
  chamber1_dead_volume_m3: 1.0e-3
  chamber2_dead_volume_m3: 1.0e-3
  bulk_modulus_pa: 2.0e8
  flow_gain: 4.0e-8
  supply_pressure_pa: 7.0e6
  return_pressure_pa: 0.0
  # SET: what the controller is told about the loop (docs/controller.md §6):
  # the valve's spool, how old a sample is, when a command acts.
  spool_order: none
  sensor_latency_cycles: 0
  command_delay_cycles: 1
controllers:
  # The rig ARCNN of configs/emulated-rig.yaml; ARC = it without the network.
  arc_from_arcnn: true
  arcnn:
    k1: 100.0
    k2: 2000.0
    k3: 250.0
    theta_min: [0.0, 0.0, -500.0, 0.0]
    theta_max: [800.0, 100.0, 500.0, 7.0e-11]
    theta_init: [60.0, 5.0, 0.0, 4.0e-12]
    valve_gain_estimate: true
    valve_gain_init: 1.0
    valve_gain_min: 0.2
    valve_gain_max: 2.0
    # SET: the valve's input range (V).  Required: 0 would mean no limit.
    valve_limit_v: 10.0
    force_loop_phase_margin_deg: 35.0
    # The paper's direct adaptation diverges in the loop a CAN rig closes
    # (spec §5): `control` refuses it.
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
      pressure_observer_gain: 0.2
    network:
      channel: input
      input_scale: [1.0, 1.0]
      grid: [[-1.0, -0.333, 0.333, 1.0], [-1.0, -0.333, 0.333, 1.0]]
      width: 0.5
      initial_weight: 0.0
      weight_min: -2.5
      weight_max: 2.5
  pid:
    kp: 30.0
    ki: 0.0
    kd: 10.0
    velocity_feedforward_v_per_m_s: 2.67
    # SET: as above.
    valve_limit_v: 10.0
  velocity:
    source: measured
trajectory:
  # A small first motion: back and forth over 1 cm from wherever the axis
  # was armed, 2 s per move, 2 s dwell (peak 1.1 cm/s, 1.9 cm/s²).  Raise
  # it step by step once the rig tracks this one.
  kind: point_to_point
  distance_m: 0.01
  move_time_s: 2.0
  dwell_s: 2.0
  # Every reference is checked against these bounds before anything runs.
  velocity_limit_m_s: 0.02
  acceleration_limit_m_s2: 0.1
supervisor:
  # Arm only on an explicit request (SIGUSR2), never by itself.
  auto_enable: false
  arm_after_valid_cycles: 100
  # Arm only with the axis at rest (measured |velocity|).
  arm_velocity_max_m_s: 0.002
  sensor_timeout_s: 0.005
  # SET: the envelope in the position sensor's coordinates, inside the
  # stroke with a margin; a fault (valve safe) outside it.
  position_min_m: -0.1
  position_max_m: 0.1
  velocity_limit_m_s: 0.1
  # SET: the sensors' pressure range with a margin.
  pressure_min_pa: -1.0e5
  pressure_max_pa: 9.5e6
  tracking_error_limit_m: 0.005
  # SET: the valve's null (spool centred); at most 10 % of valve_limit_v.
  safe_command_v: 0.0
# Emulated rig only (`arcnn-hil plant` on vcan0): the axis, its sensors and
# the emulator node.
plant:
  valve_input_limit_v: 10.0
  spool_order: none
  substeps: 2
sensors:
  position_resolution_m: 1.0e-6
  velocity_resolution_m_s: 1.0e-6
  pressure_full_scale_pa: 10.0e6
  pressure_bits: 16
emulator:
  mode: sync
  command_timeout_s: 0.02
  safe_command_v: 0.0
