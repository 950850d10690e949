"""Benchmarks (timings go here, never in tests)."""
