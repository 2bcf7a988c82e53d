"""Benchmarks of the project: scripts that print tables, not tests (``python -m harness.bench.<name>``)."""
