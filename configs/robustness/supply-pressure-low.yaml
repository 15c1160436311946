# Supply pressure 5 MPa where the model says 7 MPa (a tired pump).
extends: ../emulated-rig.yaml
name: robustness-supply-pressure-low
plant:
  supply_pressure_pa: 5.0e6
