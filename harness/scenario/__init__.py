"""Scenarios: what a run is told before any engine runs it.

- :mod:`harness.scenario.overrides`: what a scenario's own settings do to ``--set`` values.
"""
