name: rig
supervisor: {sensor_timeout_s: 0.02, safe_command_v: 0.0, sensor_timeout_s: 5.0}
