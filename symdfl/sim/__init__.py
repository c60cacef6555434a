"""Simulation: generated-code integrators (switch-locating RK4, Rodas4), the run loops, the
trajectory and its metrics, and the independent numpy + Radau reference."""
