"""Benchmarks of the simulation of record's behaviour (not its speed: see benchmarks.speed)."""
