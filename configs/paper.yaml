# The paper's simulation (Hu & Qiu 2016), as faithful as a sampled loop gets:
# Ts = 0.1 ms, no transport delay, no valve limit, ideal sensors, the paper's
# gains with Γ1 decoded as in spec §4.  Not a rig configuration: see §5.
name: paper
loop:
  period_s: 1.0e-4
  command_delay_cycles: 0
  spin_margin_s: 2.0e-5
plant:
  valve_input_limit_v: 0.0
  spool_order: none
  substeps: 1
sensors:
  position_resolution_m: 0.0
  velocity_resolution_m_s: 0.0
  pressure_bits: 0
controllers:
  arc_from_arcnn: false
  # No valve limit in the paper (valve_limit_v 0 everywhere): allowed only
  # with this flag, which `control` and `run` refuse (no valve is unlimited).
  valve_unlimited: true
  arcnn:
    k1: 250.0
    k2: 100.0
    k3: 50.0
    theta_min: [60.0, -20.0, -50.0, 4.0e-12]
    theta_max: [100.0, 20.0, 50.0, 10.0e-12]
    theta_init: [60.0, 0.0, 0.0, 4.0e-12]
    adaptation: direct
    direct:
      gamma: [50.0, 20.0, 1.0e-15, 1.0e-10]   # Γ1
      network_gain: 10.0                      # Γ2 = diag(10, ..., 10)
    network:
      channel: force
      centres: [[-0.8, -0.8], [-0.4, -0.4], [0.0, 0.0], [0.4, 0.4], [0.8, 0.8]]
      width: 5.0
      initial_weight: 10.0
      # Not given by the paper; ±100 N is wide against W(0) = 10 N.
      weight_min: -100.0
      weight_max: 100.0
  arc:
    k1: 100.0
    k2: 80.0
    k3: 50.0
    theta_min: [60.0, -20.0, -50.0, 4.0e-12]
    theta_max: [100.0, 20.0, 50.0, 10.0e-12]
    theta_init: [60.0, 0.0, 0.0, 4.0e-12]
    adaptation: direct
    direct:
      gamma: [100.0, 30.0, 50.0, 1.0e-30]
    network:
      channel: none
  pid:
    kp: 200.0
    ki: 0.0
    kd: 50.0
trajectory:
  kind: paper
  # The paper's ±1 m sine is far beyond a rig's first motion (the defaults,
  # 5 cm/s and 0.5 m/s²): its bounds are 1.25 m/s and 1.61 m/s².
  velocity_limit_m_s: 2.0
  acceleration_limit_m_s2: 10.0
sim:
  # The paper's loop has no transport delay, which no bus can give: simulate
  # it directly (`--bus` is refused with this config for the same reason).
  transport: direct
  duration_s: 20.0
  steady_start_s: 10.0
