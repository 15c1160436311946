# A zero velocity limit.
extends: ../../configs/emulated-rig.yaml
supervisor: {velocity_limit_m_s: 0.0}
