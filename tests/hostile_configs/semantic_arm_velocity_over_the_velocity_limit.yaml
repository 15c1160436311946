# Arming 'at rest' up to 5 m/s, above the velocity fault.
extends: ../../configs/emulated-rig.yaml
supervisor: {arm_velocity_max_m_s: 5.0}
