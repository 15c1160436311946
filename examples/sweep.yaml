# `arcnn-hil sweep examples/sweep.yaml --out /tmp/sweep`: how robust is each controller
# to the plant it did not expect?  Load mass, friction and oil stiffness drawn at random
# (the controllers' nominal model stays at the configuration's values), 5 s runs.
controllers: [arcnn, arc, pid]
cases: [1, 4]
transport: direct
fixed:
  sim.duration_s: 5.0
  sim.steady_start_s: 2.5
metric: steady_max_error_m
bound: 5.0e-4
monte_carlo:
  samples: 20
  seed: 1
  parameters:
    plant.mass_kg: {distribution: uniform, low: 30.0, high: 60.0}
    plant.coulomb_friction_n: {distribution: normal, mean: 10.0, std: 3.0, min: 0.0}
    plant.bulk_modulus_pa: {distribution: log-uniform, low: 1.0e8, high: 4.0e8}
