# A negative tracking-error limit.
extends: ../../configs/emulated-rig.yaml
supervisor: {tracking_error_limit_m: -0.01}
