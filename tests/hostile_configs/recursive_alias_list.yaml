name: rig
trajectory: &t [1, 2, *t]
