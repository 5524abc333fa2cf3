"""Eq. (1)-(2) quadcopter physics: one set of equations, a scalar and a batch (numpy) path."""
