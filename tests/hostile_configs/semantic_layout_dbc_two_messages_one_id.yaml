# A DBC in which two of our messages share one ID.
extends: ../../configs/emulated-rig.yaml
layout: {frames_path: bases/frames_two_messages_one_id.yaml}
