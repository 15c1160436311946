# A 1.25 m/s reference under a 1 m/s velocity fault.
extends: ../../configs/emulated-rig.yaml
supervisor: {velocity_limit_m_s: 1.0}
