# Expected outcomes of the semantic hostile configurations (semantic_*.yaml): values the
# reader takes but the tree refuses (safety values, resources, layout, bus load, the
# reference, real-time refusals; runtime/config/tree.py, runtime/app.py).  Format:
# tests/hostile_configs/README.md.

# --- bus_only_socketcan
- file: semantic_bus_only_socketcan.yaml
  command: check-config
  exit: 2
  message: "means no valve limit"
  key: "controllers.arcnn.valve_limit_v"
- file: semantic_bus_only_socketcan.yaml
  command: sim
  args: ["--controller", "pid", "--case", "1", "--duration-s", "0.05", "--jobs", "1"]
  exit: 2
  message: "means no valve limit"
  key: "controllers.arcnn.valve_limit_v"
- file: semantic_bus_only_socketcan.yaml
  command: run
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "means no valve limit"
  key: "controllers.arcnn.valve_limit_v"
- file: semantic_bus_only_socketcan.yaml
  command: control
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "means no valve limit"
  key: "controllers.arcnn.valve_limit_v"

# --- name_only
- file: semantic_name_only.yaml
  command: check-config
  exit: 2
  message: "means no valve limit"
  key: "controllers.arcnn.valve_limit_v"
- file: semantic_name_only.yaml
  command: sim
  args: ["--controller", "pid", "--case", "1", "--duration-s", "0.05", "--jobs", "1"]
  exit: 2
  message: "means no valve limit"
  key: "controllers.arcnn.valve_limit_v"
- file: semantic_name_only.yaml
  command: plant
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "means no valve limit"
  key: "controllers.arcnn.valve_limit_v"

# --- valve_limit_zero_pid
- file: semantic_valve_limit_zero_pid.yaml
  command: check-config
  exit: 2
  message: "means no valve limit"
  key: "controllers.pid.valve_limit_v"
- file: semantic_valve_limit_zero_pid.yaml
  command: sim
  args: ["--controller", "pid", "--case", "1", "--duration-s", "0.05", "--jobs", "1"]
  exit: 2
  message: "means no valve limit"
  key: "controllers.pid.valve_limit_v"
- file: semantic_valve_limit_zero_pid.yaml
  command: control
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "means no valve limit"
  key: "controllers.pid.valve_limit_v"

# --- valve_limit_zero_arc_own_section
- file: semantic_valve_limit_zero_arc_own_section.yaml
  command: check-config
  exit: 2
  message: "means no valve limit"
  key: "controllers.arc.valve_limit_v"
- file: semantic_valve_limit_zero_arc_own_section.yaml
  command: run
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "means no valve limit"
  key: "controllers.arc.valve_limit_v"

# --- valve_unlimited_on_a_rig
- file: semantic_valve_unlimited_on_a_rig.yaml
  command: check-config
  exit: 0
- file: semantic_valve_unlimited_on_a_rig.yaml
  command: control
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "idealised simulation only"
  key: "controllers.valve_unlimited"
- file: semantic_valve_unlimited_on_a_rig.yaml
  command: run
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "idealised simulation only"
  key: "controllers.valve_unlimited"

# --- direct_adaptation_on_a_rig
- file: semantic_direct_adaptation_on_a_rig.yaml
  command: check-config
  exit: 0
- file: semantic_direct_adaptation_on_a_rig.yaml
  command: control
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "diverges"
  key: "controllers.arcnn.adaptation"
- file: semantic_direct_adaptation_on_a_rig.yaml
  command: control
  args: ["--duration-s", "0.05", "--controller", "arc"]
  exit: 2
  message: "diverges"
  key: "controllers.arcnn.adaptation"

# --- paper_over_the_bus
- file: semantic_paper_over_the_bus.yaml
  command: sim
  args: ["--bus", "--controller", "pid", "--case", "1", "--duration-s", "0.05", "--jobs", "1"]
  exit: 2
  message: "--direct"
  key: "loop.command_delay_cycles"
- file: semantic_paper_over_the_bus.yaml
  command: run
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "idealised"
  key: "controllers.valve_unlimited"
- file: semantic_paper_over_the_bus.yaml
  command: plant
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "no bus can close a loop without delay"
  key: "loop.command_delay_cycles"

# --- command_delay_zero_over_bus
- file: semantic_command_delay_zero_over_bus.yaml
  command: check-config
  exit: 2
  message: "at least one cycle of delay"
  key: "loop.command_delay_cycles"
- file: semantic_command_delay_zero_over_bus.yaml
  command: sim
  args: ["--controller", "pid", "--case", "1", "--duration-s", "0.05", "--jobs", "1"]
  exit: 2
  message: "at least one cycle of delay"
  key: "loop.command_delay_cycles"
- file: semantic_command_delay_zero_over_bus.yaml
  command: run
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "at least one cycle of delay"
  key: "loop.command_delay_cycles"
- file: semantic_command_delay_zero_over_bus.yaml
  command: control
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "at least one cycle of delay"
  key: "loop.command_delay_cycles"
- file: semantic_command_delay_zero_over_bus.yaml
  command: plant
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "at least one cycle of delay"
  key: "loop.command_delay_cycles"

# --- supervisor_safe_command_50
- file: semantic_supervisor_safe_command_50.yaml
  command: check-config
  exit: 2
  message: "allowed [-1.0, 1.0]"
  key: "supervisor.safe_command_v"
- file: semantic_supervisor_safe_command_50.yaml
  command: sim
  args: ["--controller", "pid", "--case", "1", "--duration-s", "0.05", "--jobs", "1"]
  exit: 2
  message: "allowed [-1.0, 1.0]"
  key: "supervisor.safe_command_v"
- file: semantic_supervisor_safe_command_50.yaml
  command: run
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "allowed [-1.0, 1.0]"
  key: "supervisor.safe_command_v"
- file: semantic_supervisor_safe_command_50.yaml
  command: control
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "allowed [-1.0, 1.0]"
  key: "supervisor.safe_command_v"
- file: semantic_supervisor_safe_command_50.yaml
  command: plant
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "allowed [-1.0, 1.0]"
  key: "supervisor.safe_command_v"

# --- supervisor_safe_command_over_a_small_valve
- file: semantic_supervisor_safe_command_over_a_small_valve.yaml
  command: check-config
  exit: 2
  message: "allowed [-0.2, 0.2] V"
  key: "supervisor.safe_command_v"
- file: semantic_supervisor_safe_command_over_a_small_valve.yaml
  command: sim
  args: ["--controller", "pid", "--case", "1", "--duration-s", "0.05", "--jobs", "1"]
  exit: 2
  message: "allowed [-0.2, 0.2] V"
  key: "supervisor.safe_command_v"
- file: semantic_supervisor_safe_command_over_a_small_valve.yaml
  command: control
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "allowed [-0.2, 0.2] V"
  key: "supervisor.safe_command_v"

# --- emulator_safe_command_10
- file: semantic_emulator_safe_command_10.yaml
  command: check-config
  exit: 2
  message: "allowed [-1.0, 1.0]"
  key: "emulator.safe_command_v"
- file: semantic_emulator_safe_command_10.yaml
  command: sim
  args: ["--controller", "pid", "--case", "1", "--duration-s", "0.05", "--jobs", "1"]
  exit: 2
  message: "allowed [-1.0, 1.0]"
  key: "emulator.safe_command_v"
- file: semantic_emulator_safe_command_10.yaml
  command: run
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "allowed [-1.0, 1.0]"
  key: "emulator.safe_command_v"
- file: semantic_emulator_safe_command_10.yaml
  command: plant
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "allowed [-1.0, 1.0]"
  key: "emulator.safe_command_v"

# --- emulator_safe_command_over_the_plant_valve
- file: semantic_emulator_safe_command_over_the_plant_valve.yaml
  command: check-config
  exit: 2
  message: "allowed [-0.2, 0.2] V"
  key: "emulator.safe_command_v"
- file: semantic_emulator_safe_command_over_the_plant_valve.yaml
  command: sim
  args: ["--controller", "pid", "--case", "1", "--duration-s", "0.05", "--jobs", "1"]
  exit: 2
  message: "allowed [-0.2, 0.2] V"
  key: "emulator.safe_command_v"
- file: semantic_emulator_safe_command_over_the_plant_valve.yaml
  command: plant
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "allowed [-0.2, 0.2] V"
  key: "emulator.safe_command_v"

# --- position_range_inverted
- file: semantic_position_range_inverted.yaml
  command: check-config
  exit: 2
  message: "must be below"
  key: "supervisor.position_min_m"
- file: semantic_position_range_inverted.yaml
  command: sim
  args: ["--controller", "pid", "--case", "1", "--duration-s", "0.05", "--jobs", "1"]
  exit: 2
  message: "must be below"
  key: "supervisor.position_min_m"
- file: semantic_position_range_inverted.yaml
  command: run
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "must be below"
  key: "supervisor.position_min_m"
- file: semantic_position_range_inverted.yaml
  command: control
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "must be below"
  key: "supervisor.position_min_m"
- file: semantic_position_range_inverted.yaml
  command: plant
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "must be below"
  key: "supervisor.position_min_m"

# --- position_range_empty
- file: semantic_position_range_empty.yaml
  command: check-config
  exit: 2
  message: "must be below"
  key: "supervisor.position_min_m"
- file: semantic_position_range_empty.yaml
  command: control
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "must be below"
  key: "supervisor.position_min_m"

# --- pressure_range_inverted
- file: semantic_pressure_range_inverted.yaml
  command: check-config
  exit: 2
  message: "must be below"
  key: "supervisor.pressure_min_pa"
- file: semantic_pressure_range_inverted.yaml
  command: sim
  args: ["--controller", "pid", "--case", "1", "--duration-s", "0.05", "--jobs", "1"]
  exit: 2
  message: "must be below"
  key: "supervisor.pressure_min_pa"
- file: semantic_pressure_range_inverted.yaml
  command: control
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "must be below"
  key: "supervisor.pressure_min_pa"

# --- emulator_command_timeout_1us
- file: semantic_emulator_command_timeout_1us.yaml
  command: check-config
  exit: 2
  message: "out of range"
  key: "emulator.command_timeout_s"
- file: semantic_emulator_command_timeout_1us.yaml
  command: sim
  args: ["--controller", "pid", "--case", "1", "--duration-s", "0.05", "--jobs", "1"]
  exit: 2
  message: "out of range"
  key: "emulator.command_timeout_s"
- file: semantic_emulator_command_timeout_1us.yaml
  command: plant
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "out of range"
  key: "emulator.command_timeout_s"

# --- emulator_command_timeout_2_periods
- file: semantic_emulator_command_timeout_2_periods.yaml
  command: check-config
  exit: 2
  message: "below 3 sample periods"
  key: "emulator.command_timeout_s"
- file: semantic_emulator_command_timeout_2_periods.yaml
  command: run
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "below 3 sample periods"
  key: "emulator.command_timeout_s"
- file: semantic_emulator_command_timeout_2_periods.yaml
  command: plant
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "below 3 sample periods"
  key: "emulator.command_timeout_s"

# --- sensor_timeout_2_periods
- file: semantic_sensor_timeout_2_periods.yaml
  command: check-config
  exit: 2
  message: "allowed at least 3 loop periods"
  key: "supervisor.sensor_timeout_s"
- file: semantic_sensor_timeout_2_periods.yaml
  command: sim
  args: ["--controller", "pid", "--case", "1", "--duration-s", "0.05", "--jobs", "1"]
  exit: 2
  message: "allowed at least 3 loop periods"
  key: "supervisor.sensor_timeout_s"
- file: semantic_sensor_timeout_2_periods.yaml
  command: control
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "allowed at least 3 loop periods"
  key: "supervisor.sensor_timeout_s"

# --- arm_velocity_over_the_velocity_limit
- file: semantic_arm_velocity_over_the_velocity_limit.yaml
  command: check-config
  exit: 2
  message: "below velocity_limit_m_s"
  key: "supervisor.arm_velocity_max_m_s"
- file: semantic_arm_velocity_over_the_velocity_limit.yaml
  command: control
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "below velocity_limit_m_s"
  key: "supervisor.arm_velocity_max_m_s"

# --- tracking_error_limit_zero
- file: semantic_tracking_error_limit_zero.yaml
  command: check-config
  exit: 2
  message: "out of range"
  key: "supervisor.tracking_error_limit_m"
- file: semantic_tracking_error_limit_zero.yaml
  command: control
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "out of range"
  key: "supervisor.tracking_error_limit_m"

# --- tracking_error_limit_negative
- file: semantic_tracking_error_limit_negative.yaml
  command: check-config
  exit: 2
  message: "out of range"
  key: "supervisor.tracking_error_limit_m"
- file: semantic_tracking_error_limit_negative.yaml
  command: sim
  args: ["--controller", "pid", "--case", "1", "--duration-s", "0.05", "--jobs", "1"]
  exit: 2
  message: "out of range"
  key: "supervisor.tracking_error_limit_m"

# --- velocity_limit_zero
- file: semantic_velocity_limit_zero.yaml
  command: check-config
  exit: 2
  message: "out of range"
  key: "supervisor.velocity_limit_m_s"
- file: semantic_velocity_limit_zero.yaml
  command: run
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "out of range"
  key: "supervisor.velocity_limit_m_s"

# --- gather_deadline_after_its_cap
- file: semantic_gather_deadline_after_its_cap.yaml
  command: check-config
  exit: 2
  message: "at most gather_cap_fraction"
  key: "node.gather_deadline_fraction"
- file: semantic_gather_deadline_after_its_cap.yaml
  command: control
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "at most gather_cap_fraction"
  key: "node.gather_deadline_fraction"

# --- sim_duration_999999
- file: semantic_sim_duration_999999.yaml
  command: check-config
  exit: 2
  message: "samples to record"
  key: "sim.duration_s"
- file: semantic_sim_duration_999999.yaml
  command: sim
  args: ["--controller", "pid", "--case", "1", "--jobs", "1"]
  exit: 2
  message: "samples to record"
  key: "sim.duration_s"

# --- sim_duration_just_over
- file: semantic_sim_duration_just_over.yaml
  command: check-config
  exit: 2
  message: "allowed at most 2000000"
  key: "sim.duration_s"
- file: semantic_sim_duration_just_over.yaml
  command: sim
  args: ["--controller", "pid", "--case", "1", "--jobs", "1"]
  exit: 2
  message: "allowed at most 2000000"
  key: "sim.duration_s"

# --- sim_fast_loop_long_run
- file: semantic_sim_fast_loop_long_run.yaml
  command: check-config
  exit: 2
  message: "samples to record"
  key: "sim.duration_s"
- file: semantic_sim_fast_loop_long_run.yaml
  command: sim
  args: ["--controller", "pid", "--case", "1", "--jobs", "1"]
  exit: 2
  message: "samples to record"
  key: "sim.duration_s"

# --- grid_2x1500
- file: semantic_grid_2x1500.yaml
  command: check-config
  exit: 2
  message: "allowed at most 1024"
  key: "controllers.arcnn.network.grid"
- file: semantic_grid_2x1500.yaml
  command: sim
  args: ["--controller", "pid", "--case", "1", "--duration-s", "0.05", "--jobs", "1"]
  exit: 2
  message: "allowed at most 1024"
  key: "controllers.arcnn.network.grid"
- file: semantic_grid_2x1500.yaml
  command: control
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "allowed at most 1024"
  key: "controllers.arcnn.network.grid"

# --- grid_40x40
- file: semantic_grid_40x40.yaml
  command: check-config
  exit: 2
  message: "1600 nodes"
  key: "controllers.arcnn.network.grid"
- file: semantic_grid_40x40.yaml
  command: run
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "1600 nodes"
  key: "controllers.arcnn.network.grid"

# --- grid_unsorted
- file: semantic_grid_unsorted.yaml
  command: check-config
  exit: 2
  message: "strictly increasing"
  key: "controllers.arcnn.network.grid[0]"
- file: semantic_grid_unsorted.yaml
  command: sim
  args: ["--controller", "pid", "--case", "1", "--duration-s", "0.05", "--jobs", "1"]
  exit: 2
  message: "strictly increasing"
  key: "controllers.arcnn.network.grid[0]"
- file: semantic_grid_unsorted.yaml
  command: control
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "strictly increasing"
  key: "controllers.arcnn.network.grid[0]"

# --- grid_duplicate_value
- file: semantic_grid_duplicate_value.yaml
  command: check-config
  exit: 2
  message: "strictly increasing"
  key: "controllers.arcnn.network.grid[1]"
- file: semantic_grid_duplicate_value.yaml
  command: sim
  args: ["--controller", "pid", "--case", "1", "--duration-s", "0.05", "--jobs", "1"]
  exit: 2
  message: "strictly increasing"
  key: "controllers.arcnn.network.grid[1]"

# --- grid_empty_axis
- file: semantic_grid_empty_axis.yaml
  command: check-config
  exit: 2
  message: "is empty"
  key: "controllers.arcnn.network.grid[0]"
- file: semantic_grid_empty_axis.yaml
  command: run
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "is empty"
  key: "controllers.arcnn.network.grid[0]"

# --- centres_2000
- file: semantic_centres_2000.yaml
  command: check-config
  exit: 2
  message: "allowed at most 1024"
  key: "controllers.arcnn.network.centres"
- file: semantic_centres_2000.yaml
  command: sim
  args: ["--controller", "pid", "--case", "1", "--duration-s", "0.05", "--jobs", "1"]
  exit: 2
  message: "allowed at most 1024"
  key: "controllers.arcnn.network.centres"

# --- centres_duplicate
- file: semantic_centres_duplicate.yaml
  command: check-config
  exit: 2
  message: "lists a centre twice"
  key: "controllers.arcnn.network.centres"
- file: semantic_centres_duplicate.yaml
  command: control
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "lists a centre twice"
  key: "controllers.arcnn.network.centres"

# --- sines_100
- file: semantic_sines_100.yaml
  command: check-config
  exit: 2
  message: "allowed at most 64"
  key: "trajectory.sine_amplitudes_m"
- file: semantic_sines_100.yaml
  command: sim
  args: ["--controller", "pid", "--case", "1", "--duration-s", "0.05", "--jobs", "1"]
  exit: 2
  message: "allowed at most 64"
  key: "trajectory.sine_amplitudes_m"

# --- layout_frames_missing
- file: semantic_layout_frames_missing.yaml
  command: check-config
  exit: 2
  message: "cannot read frame mapping"
  key: "layout.frames_path"
- file: semantic_layout_frames_missing.yaml
  command: sim
  args: ["--controller", "pid", "--case", "1", "--duration-s", "0.05", "--jobs", "1"]
  exit: 2
  message: "cannot read frame mapping"
  key: "layout.frames_path"
- file: semantic_layout_frames_missing.yaml
  command: run
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "cannot read frame mapping"
  key: "layout.frames_path"
- file: semantic_layout_frames_missing.yaml
  command: control
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "cannot read frame mapping"
  key: "layout.frames_path"
- file: semantic_layout_frames_missing.yaml
  command: plant
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "cannot read frame mapping"
  key: "layout.frames_path"

# --- layout_dbc_missing
- file: semantic_layout_dbc_missing.yaml
  command: check-config
  exit: 2
  message: "no-such.dbc"
  key: "layout.dbc_path"
- file: semantic_layout_dbc_missing.yaml
  command: sim
  args: ["--controller", "pid", "--case", "1", "--duration-s", "0.05", "--jobs", "1"]
  exit: 2
  message: "no-such.dbc"
  key: "layout.dbc_path"
- file: semantic_layout_dbc_missing.yaml
  command: run
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "no-such.dbc"
  key: "layout.dbc_path"

# --- layout_valve_on_the_position_id
- file: semantic_layout_valve_on_the_position_id.yaml
  command: check-config
  exit: 2
  message: "share CAN ID"
  key: "layout.can_ids"
- file: semantic_layout_valve_on_the_position_id.yaml
  command: sim
  args: ["--controller", "pid", "--case", "1", "--duration-s", "0.05", "--jobs", "1"]
  exit: 2
  message: "share CAN ID"
  key: "layout.can_ids"
- file: semantic_layout_valve_on_the_position_id.yaml
  command: run
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "share CAN ID"
  key: "layout.can_ids"
- file: semantic_layout_valve_on_the_position_id.yaml
  command: control
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "share CAN ID"
  key: "layout.can_ids"
- file: semantic_layout_valve_on_the_position_id.yaml
  command: plant
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "share CAN ID"
  key: "layout.can_ids"

# --- layout_two_overrides_on_one_id
- file: semantic_layout_two_overrides_on_one_id.yaml
  command: check-config
  exit: 2
  message: "share CAN ID"
  key: "layout.can_ids"
- file: semantic_layout_two_overrides_on_one_id.yaml
  command: sim
  args: ["--controller", "pid", "--case", "1", "--duration-s", "0.05", "--jobs", "1"]
  exit: 2
  message: "share CAN ID"
  key: "layout.can_ids"
- file: semantic_layout_two_overrides_on_one_id.yaml
  command: plant
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "share CAN ID"
  key: "layout.can_ids"

# --- layout_sync_on_the_valve_id
- file: semantic_layout_sync_on_the_valve_id.yaml
  command: check-config
  exit: 2
  message: "share CAN ID"
  key: "layout.can_ids"
- file: semantic_layout_sync_on_the_valve_id.yaml
  command: control
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "share CAN ID"
  key: "layout.can_ids"

# --- layout_dbc_two_messages_one_id
- file: semantic_layout_dbc_two_messages_one_id.yaml
  command: check-config
  exit: 2
  message: "duplicate message ID 386"
  key: "layout.frames_path"
- file: semantic_layout_dbc_two_messages_one_id.yaml
  command: sim
  args: ["--controller", "pid", "--case", "1", "--duration-s", "0.05", "--jobs", "1"]
  exit: 2
  message: "duplicate message ID 386"
  key: "layout.frames_path"
- file: semantic_layout_dbc_two_messages_one_id.yaml
  command: run
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "duplicate message ID 386"
  key: "layout.frames_path"
- file: semantic_layout_dbc_two_messages_one_id.yaml
  command: plant
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "duplicate message ID 386"
  key: "layout.frames_path"

# --- bus_load_125k
- file: semantic_bus_load_125k.yaml
  command: check-config
  exit: 3
  message: "exceeds bus_load_limit_pct"
  key: "bus.bus_load_limit_pct"
- file: semantic_bus_load_125k.yaml
  command: sim
  args: ["--controller", "pid", "--case", "1", "--duration-s", "0.05", "--jobs", "1"]
  exit: 3
  message: "exceeds bus_load_limit_pct"
  key: "bus.bus_load_limit_pct"
- file: semantic_bus_load_125k.yaml
  command: run
  args: ["--duration-s", "0.05"]
  exit: 3
  message: "exceeds bus_load_limit_pct"
  key: "bus.bus_load_limit_pct"
- file: semantic_bus_load_125k.yaml
  command: control
  args: ["--duration-s", "0.05"]
  exit: 3
  message: "exceeds bus_load_limit_pct"
  key: "bus.bus_load_limit_pct"
- file: semantic_bus_load_125k.yaml
  command: plant
  args: ["--duration-s", "0.05"]
  exit: 3
  message: "exceeds bus_load_limit_pct"
  key: "bus.bus_load_limit_pct"

# --- bus_load_limit_10
- file: semantic_bus_load_limit_10.yaml
  command: check-config
  exit: 3
  message: "exceeds bus_load_limit_pct"
  key: "bus.bus_load_limit_pct"
- file: semantic_bus_load_limit_10.yaml
  command: sim
  args: ["--controller", "pid", "--case", "1", "--duration-s", "0.05", "--jobs", "1"]
  exit: 3
  message: "exceeds bus_load_limit_pct"
  key: "bus.bus_load_limit_pct"
- file: semantic_bus_load_limit_10.yaml
  command: control
  args: ["--duration-s", "0.05"]
  exit: 3
  message: "exceeds bus_load_limit_pct"
  key: "bus.bus_load_limit_pct"

# --- bus_load_fast_loop
- file: semantic_bus_load_fast_loop.yaml
  command: check-config
  exit: 3
  message: "exceeds bus_load_limit_pct"
  key: "bus.bus_load_limit_pct"
- file: semantic_bus_load_fast_loop.yaml
  command: sim
  args: ["--controller", "pid", "--case", "1", "--duration-s", "0.05", "--jobs", "1"]
  exit: 3
  message: "exceeds bus_load_limit_pct"
  key: "bus.bus_load_limit_pct"
- file: semantic_bus_load_fast_loop.yaml
  command: run
  args: ["--duration-s", "0.05"]
  exit: 3
  message: "exceeds bus_load_limit_pct"
  key: "bus.bus_load_limit_pct"
- file: semantic_bus_load_fast_loop.yaml
  command: plant
  args: ["--duration-s", "0.05"]
  exit: 3
  message: "exceeds bus_load_limit_pct"
  key: "bus.bus_load_limit_pct"

# --- bus_fd
- file: semantic_bus_fd.yaml
  command: check-config
  exit: 3
  message: "not modelled"
  key: "bus.fd"
- file: semantic_bus_fd.yaml
  command: control
  args: ["--duration-s", "0.05"]
  exit: 3
  message: "not modelled"
  key: "bus.fd"

# --- trajectory_fast_sine
- file: semantic_trajectory_fast_sine.yaml
  command: check-config
  exit: 2
  message: "reaches up to"
  key: "trajectory"
- file: semantic_trajectory_fast_sine.yaml
  command: sim
  args: ["--controller", "pid", "--case", "1", "--duration-s", "0.05", "--jobs", "1"]
  exit: 2
  message: "reaches up to"
  key: "trajectory"
- file: semantic_trajectory_fast_sine.yaml
  command: control
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "reaches up to"
  key: "trajectory"

# --- trajectory_over_its_velocity_limit
- file: semantic_trajectory_over_its_velocity_limit.yaml
  command: check-config
  exit: 2
  message: "reaches up to"
  key: "trajectory.velocity_limit_m_s"
- file: semantic_trajectory_over_its_velocity_limit.yaml
  command: sim
  args: ["--controller", "pid", "--case", "1", "--duration-s", "0.05", "--jobs", "1"]
  exit: 2
  message: "reaches up to"
  key: "trajectory.velocity_limit_m_s"
- file: semantic_trajectory_over_its_velocity_limit.yaml
  command: control
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "reaches up to"
  key: "trajectory.velocity_limit_m_s"

# --- trajectory_over_its_acceleration_limit
- file: semantic_trajectory_over_its_acceleration_limit.yaml
  command: check-config
  exit: 2
  message: "reaches up to"
  key: "trajectory.acceleration_limit_m_s2"
- file: semantic_trajectory_over_its_acceleration_limit.yaml
  command: control
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "reaches up to"
  key: "trajectory.acceleration_limit_m_s2"

# --- trajectory_starts_with_a_step
- file: semantic_trajectory_starts_with_a_step.yaml
  command: check-config
  exit: 2
  message: "starts moving with a step"
  key: "trajectory.ramp_in_s"
- file: semantic_trajectory_starts_with_a_step.yaml
  command: sim
  args: ["--controller", "pid", "--case", "1", "--duration-s", "0.05", "--jobs", "1"]
  exit: 2
  message: "starts moving with a step"
  key: "trajectory.ramp_in_s"
- file: semantic_trajectory_starts_with_a_step.yaml
  command: run
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "starts moving with a step"
  key: "trajectory.ramp_in_s"

# --- trajectory_leaves_the_envelope
- file: semantic_trajectory_leaves_the_envelope.yaml
  command: check-config
  exit: 2
  message: "moves up to 2 m"
  key: "trajectory"
- file: semantic_trajectory_leaves_the_envelope.yaml
  command: control
  args: ["--duration-s", "0.05"]
  exit: 2
  message: "moves up to 2 m"
  key: "trajectory"

# --- trajectory_faster_than_the_velocity_fault
- file: semantic_trajectory_faster_than_the_velocity_fault.yaml
  command: check-config
  exit: 2
  message: "below supervisor.velocity_limit_m_s"
  key: "trajectory"
- file: semantic_trajectory_faster_than_the_velocity_fault.yaml
  command: sim
  args: ["--controller", "pid", "--case", "1", "--duration-s", "0.05", "--jobs", "1"]
  exit: 2
  message: "below supervisor.velocity_limit_m_s"
  key: "trajectory"

# --- valid_rig_template
- file: semantic_valid_rig_template.yaml
  command: check-config
  exit: 0
- file: semantic_valid_rig_template.yaml
  command: control
  args: ["--duration-s", "-1"]
  exit: 2
  message: "allowed (0, 1e+12] s"
  key: "--duration-s"
- file: semantic_valid_rig_template.yaml
  command: run
  args: ["--duration-s", "nan"]
  exit: 2
  message: "allowed (0, 1e+12] s"
  key: "--duration-s"
- file: semantic_valid_rig_template.yaml
  command: plant
  args: ["--duration-s", "0"]
  exit: 2
  message: "allowed (0, 1e+12] s"
  key: "--duration-s"
- file: semantic_valid_rig_template.yaml
  command: sim
  args: ["--jobs", "0"]
  exit: 2
  message: "allowed at least 1"
  key: "--jobs"
- file: semantic_valid_rig_template.yaml
  command: sim
  args: ["--out", "/proc/arcnn-hil-nope", "--controller", "pid", "--case", "1", "--duration-s", "0.05", "--jobs", "1"]
  exit: 2
  message: "cannot be created or written"
  key: "--out"
- file: semantic_valid_rig_template.yaml
  command: check-config
  args: ["--set", "supervisor.safe_command_v=5"]
  exit: 2
  message: "allowed"
  key: "supervisor.safe_command_v"
- file: semantic_valid_rig_template.yaml
  command: check-config
  args: ["--set", "controllers.pid.valve_limit_v=0"]
  exit: 2
  message: "means no valve limit"
  key: "controllers.pid.valve_limit_v"
