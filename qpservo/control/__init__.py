"""The servo: the nominal laws and the per-tick controller that runs them through the QP."""
