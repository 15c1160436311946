# `arcnn-hil sweep examples/sweep-gains.yaml --out /tmp/gains`: a gain grid of the rig ARCNN.
# k1 (position error) times k2 (velocity error), on the default plant, cases 1 and 4, 2 s runs.
# Every run builds a controller of its own; its fused step reuses the first one's rewrite
# (runtime.control.fuse: gains are slots), so a run costs what a plant sweep's run costs.
controllers: [arcnn]
cases: [1, 4]
transport: direct
fixed:
  sim.duration_s: 2.0
  sim.steady_start_s: 1.0
metric: steady_max_error_m
bound: 2.0e-5
grid:
  controllers.arcnn.k1: [100.0, 200.0, 400.0, 800.0, 1600.0]
  controllers.arcnn.k2: [50.0, 100.0, 200.0, 400.0]
