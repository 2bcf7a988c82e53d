"""Embedding parameters chosen from a recorded series.

The attractor predictor needs an embedding dimension ``q``, a delay ``tau``, a neighbour count
``N`` and a ridge. The paper picks them by hand; this package picks them from data, and every
analysis returns its curve as well as its choice so that a user can see why:

- the delay from the first minimum of the average mutual information
  (:func:`average_mutual_information`), or from the autocorrelation
  (:func:`autocorrelation_delay`);
- the dimension from false nearest neighbours (:func:`false_nearest_neighbours`, Kennel, Brown
  and Abarbanel 1992) and from Cao's E1/E2 (:func:`cao_embedding`, Cao 1997);
- ``q``, ``N`` and the ridge by rolling-origin one-step prediction on the series itself
  (:func:`validate_predictor`): the predictor runs online through the series exactly as it
  would in the controller (the compiled kernel, :func:`dobcore.kernel.compiled.predict_series`; the
  specification :func:`dobcore.predictors.predict_series` where the kernel is not built), every
  prediction uses only the past, and the predictions after a warm-up are scored;
- :func:`recommend` chains them and returns a :class:`Recommendation` whose ``to_toml()``
  fragment has :class:`dobcore.params.AttractorParams` field names as keys.

Delays are whole numbers of samples inside this module (``lag``); the seconds a user sees are
``tau = lag * Ts``. Delay vectors are those of :func:`dobcore.embedding.delay_embed` (newest
first, eq. 2). Bad inputs (NaN, a constant series, a series too short for the requested
dimension and delay) raise :class:`dobcore.errors.ParameterError`.

Numpy and scipy only.

Examples
--------
>>> import numpy as np
>>> x = np.sin(2 * np.pi * np.arange(2000) / 100)      # 100 samples a period
>>> mi = average_mutual_information(x, max_lag=60, Ts=0.01)
>>> mi.lag, mi.tau                                     # a quarter period
(25, 0.25)

One concept a module: :mod:`.series` (input checks), :mod:`.delay`, :mod:`.dimension`,
:mod:`.validation` and :mod:`.recommend` (all together); :mod:`.io` and :mod:`.plots` are what
``attractor-dob embed`` reads and draws.
"""
from __future__ import annotations

from harness.embedding.delay import (Autocorrelation, MutualInformation, autocorrelation_delay,
                                     average_mutual_information)
from harness.embedding.dimension import (CaoResult, FalseNearestNeighbours, cao_embedding,
                                         false_nearest_neighbours)
from harness.embedding.recommend import (DELAY_FACTOR, DELAY_MARGIN, MAP_LIKE_SAMPLES, DelayCandidate,
                                         Recommendation, default_base, recommend, validation_base)
from harness.embedding.series import MI_BANDWIDTH, check_series
from harness.embedding.validation import Validation, validate_predictor

__all__ = [
    "MutualInformation",
    "Autocorrelation",
    "FalseNearestNeighbours",
    "CaoResult",
    "Validation",
    "Recommendation",
    "DelayCandidate",
    "MI_BANDWIDTH",
    "DELAY_FACTOR",
    "DELAY_MARGIN",
    "MAP_LIKE_SAMPLES",
    "check_series",
    "average_mutual_information",
    "autocorrelation_delay",
    "false_nearest_neighbours",
    "cao_embedding",
    "validate_predictor",
    "recommend",
    "default_base",
    "validation_base",
]

