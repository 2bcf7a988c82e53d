"""The co-simulation harness of attractor-dob: build the FMUs, run scenarios, sweep, choose embeddings.

A run flows ``cli -> scenario -> engine -> report``; a sweep wraps the same call
(:func:`harness.pipeline.run_one`). The packages:

- :mod:`harness.cli`: the command line ``attractor-dob`` (one thin module per subcommand);
- :mod:`harness.scenario`: scenario files, parsing, :class:`~harness.scenario.runspec.RunSpec`,
  ``--set`` overrides, exogenous inputs (disturbances, noise);
- :mod:`harness.engine`: the engines behind one interface, their record type, engine selection;
- :mod:`harness.pipeline`: ``run_one(engine, spec)`` and ``run_scenario``;
- :mod:`harness.report`: metrics, figures and the run report;
- :mod:`harness.sweep`: sweeps on Dask;
- :mod:`harness.embedding`: offline choice of the attractor embedding;
- :mod:`harness.build`: building and validating the FMUs and the SSP;
- :mod:`harness.resources`: where every non-Python file is, in a checkout or installed;
- ``harness/bench/``: benchmarks that print tables; ``harness/scripts/``: shell entry points.
"""
