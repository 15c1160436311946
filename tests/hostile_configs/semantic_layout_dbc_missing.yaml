# A DBC that is not there.
extends: ../../configs/emulated-rig.yaml
layout: {dbc_path: no-such.dbc}
