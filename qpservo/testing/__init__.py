"""Helpers shared by the tests and the benchmarks (kinematic simulation, synthetic renders,
scripted servo runs, the casadi reference). Never imported by the running controller."""
