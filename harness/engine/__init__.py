"""The engines: what runs a :class:`harness.runspec.RunSpec` and the record it returns.

- :mod:`harness.engine.record`: :class:`~harness.engine.record.LoopResult` and its columns, the
  record every engine returns.
"""
