"""Test plants that are *not* sixdof's own models, for honest identification tests.

:mod:`sixdof.benchmarks.plants.remus_independent`: a REMUS 100-class AUV simulator written independently of
:mod:`sixdof.dynamics.auv` (other fin-lift law, no Munk moment, per-axis damping, another propeller law,
actuator lags and rate limits, its own RK4 and autopilot), writing logs in the project schema.
"""
