# A frame mapping that is not there.
extends: ../../configs/emulated-rig.yaml
layout: {frames_path: no-such-frames.yaml}
