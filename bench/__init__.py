"""Benchmarks: latency, accuracy / confidence metrics, robot-following simulation."""
