# A zero tracking-error limit.
extends: ../../configs/emulated-rig.yaml
supervisor: {tracking_error_limit_m: 0.0}
