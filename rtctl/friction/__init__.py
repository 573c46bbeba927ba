"""Friction models with explicit state, shared by the observers (rtctl.core) and the simulated
plant (sim/)."""
