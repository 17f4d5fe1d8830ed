"""SUMO: the on-ramp scenario, libsumo runs, the naturalistic recording and (later) the closed loop."""
