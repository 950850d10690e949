"""Verification: simulation of the real sampled-data loop, limit cycles, checks, discrepancy."""
