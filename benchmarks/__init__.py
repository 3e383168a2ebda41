"""Benchmarks of the field, the planner and localization (scripts; importable for tests)."""
