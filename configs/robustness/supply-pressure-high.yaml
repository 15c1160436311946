# Supply pressure 10 MPa where the model says 7 MPa.
extends: ../emulated-rig.yaml
name: robustness-supply-pressure-high
plant:
  supply_pressure_pa: 10.0e6
