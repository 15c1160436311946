name: rig
loop:
	period_s: 1.0e-3
