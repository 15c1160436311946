# 1 kHz of 8-byte frames on a 125 kbit/s bus.
extends: ../../configs/emulated-rig.yaml
bus: {bitrate: 125000}
