"""One-step disturbance predictors behind one small protocol: the specification.

This module is the documented algorithm of the predictors and of the evidence blend, written
to be read (plain Python and numpy, no caches or hand-unrolled solves), and the oracle the
compiled kernel (``adob_kernel.c``, the one fast implementation, run by the FMU, the harness
and the reference loop by default) is tested against (``tests/kernel/test_compiled_kernel.py``). With
``backend = python`` the controller runs this code: the readable reference, slow.

Every predictor has ``update(value) -> float``: it takes the newest DOB estimate d(k) and
returns its prediction of d(k+1); ``ready`` says whether the prediction is the predictor's own
(False while the attractor predictor is still falling back to the estimate); ``reset()``
returns it to its state after construction. ``update2(value) -> (d1, d2)`` is ``update`` that
also returns the prediction of d(k+2) (d1 exactly as ``update`` computes it): what a
controller whose output reaches the plant one sample late feeds back
(``output_delay = 1``, see :class:`dobcore.controller.Controller`).

Kinds (the FMU parameter ``predictor``):

``none``        0: no disturbance feedback (two steps ahead: 0).
``estimate``    d(k): the DOB estimate itself, one sample late (two steps ahead: d(k)).
``linear``      2 d(k) - d(k-1): the paper's conventional first-order extrapolation (eq. 10)
                (two steps ahead: the same line, 3 d(k) - 2 d(k-1)).
``attractor``   eq. 4 on the reconstructed attractor (see :class:`AttractorPredictor`; two
                steps ahead: a second local fit, of d(j+2), on the same neighbours).
``attractor_literal``  eq. 4 as printed: about the nearest neighbour, ridge toward zero.

The controller does not feed the attractor prediction back as it is: :class:`EvidenceBlend`
moves the fed-back value between the DOB estimate and the prediction by how well the
prediction has done (``attractor``; ``attractor_literal`` is fed back as printed).
"""
from __future__ import annotations

import math
from collections import deque

import numpy as np

from .embedding import AttractorLibrary
from .errors import ParameterError
from .params import AttractorParams, literal_attractor_params

__all__ = [
    "NonePredictor",
    "EstimatePredictor",
    "LinearPredictor",
    "AttractorPredictor",
    "EvidenceBlend",
    "make_predictor",
    "predict_series",
]


class NonePredictor:
    """Predicts 0: no disturbance feedback."""

    ready = True

    def update(self, value: float) -> float:
        return 0.0

    def update2(self, value: float) -> tuple[float, float]:
        return 0.0, 0.0

    def reset(self) -> None:
        pass


class EstimatePredictor:
    """Predicts d(k+1) = d(k): the DOB estimate fed back as it is."""

    ready = True

    def update(self, value: float) -> float:
        return float(value)

    def update2(self, value: float) -> tuple[float, float]:
        v = float(value)
        return v, v

    def reset(self) -> None:
        pass


class LinearPredictor:
    """Eq. 10: d(k+1) = d(k) + (d(k) - d(k-1)); the first sample predicts d(0). Two steps
    ahead (:meth:`update2`): d(k+2) = 3 d(k) - 2 d(k-1), d(0) at the first sample."""

    ready = True

    def __init__(self):
        self._last = None

    def update(self, value: float) -> float:
        value = float(value)
        last, self._last = self._last, value
        return value if last is None else 2.0 * value - last

    def update2(self, value: float) -> tuple[float, float]:
        value = float(value)
        last, self._last = self._last, value
        if last is None:
            return value, value
        return 2.0 * value - last, 3.0 * value - 2.0 * last

    def reset(self) -> None:
        self._last = None


class AttractorPredictor:
    """Local linear ("Jacobian") prediction on the reconstructed attractor (Bando & Hori, eqs. 2, 4).

    This class is the specification of the algorithm: plain numpy, written to be read. The fast
    implementation is the compiled kernel (``adob_kernel.c``, ``attractor_update``), which the
    FMU and the harness run by default (``backend = compiled``); ``tests/kernel/test_compiled_kernel.py``
    compares the two, with the tolerance it states per quantity.

    **Embedding (eq. 2).** With lag L = tau / Ts samples and dimension q, the delay vector of the
    disturbance estimate d at sample k is ``x(k) = [d(k), d(k-L), ..., d(k-(q-1)L)]``.
    The library holds the pairs ``(x(j), d(j+1))`` whose successor is known and which are at
    least the Theiler window w (``theiler / Ts`` samples) older than the query:
    j <= k - 1 - w. It keeps the newest ``library_size`` of them.

    **Prediction (eq. 4).** The paper predicts ``x(k+1) = x(j') + A_k (x(k) - x(j'))`` with the
    Jacobian A_k fitted by least squares on the N nearest neighbours x(j) of x(k) and their
    successors. Only the first row of A_k is needed (the other components of x(k+1) are known
    samples of d), so with the expansion point ``(x_bar, d_bar)`` the fit is the affine map

        d(j+1) ~ d_bar + a . (x(j) - x_bar),     d_hat(k+1) = d_bar + a . (x(k) - x_bar),

    where ``a`` minimises ``sum_j (d(j+1) - d_bar - a . (x(j) - x_bar))^2 + lam |a - a0|^2``,
    i.e. solves the regularised normal equations ``(G + lam I) a = r + lam a0`` with
    ``G = sum_j z_j z_j^T``, ``r = sum_j z_j (d(j+1) - d_bar)``, ``z_j = x(j) - x_bar``,
    ``lam = ridge * trace(G)`` and the prior ``a0 = [1, 0, ..., 0]`` (persistence,
    ``shrink_to = persistence``) or 0 (``shrink_to = zero``). The expansion point is the
    neighbours' centroid (``expansion = centroid``, the default) or the neighbour nearest to
    x(k) (``expansion = nearest``, eq. 4 as printed). ``solver = normal`` solves the normal
    equations when ``G + lam I`` is well conditioned (:func:`well_conditioned`) and falls back
    to least squares otherwise; ``solver = lstsq`` always uses least squares (SVD, on the
    stacked system ``[Z; sqrt(lam) I] a = [y; sqrt(lam) a0]``).

    **Distance gate.** When the neighbours' mean squared distance from x(k) exceeds
    ``gate^2 q var(d)`` (var the population variance of every d since reset) the prediction
    falls back to d(k) (persistence): ``gated`` is then True. Until the library holds
    ``min_library`` rows the prediction is d(k) too and ``ready`` is False.

    **Neighbour search.** ``search = exact`` takes the N nearest rows of the whole library at
    every sample (Euclidean distance). ``search = tracking``
    (the default) follows the flow: the neighbours of x(k+1) are the time-successors
    j + 1 of the neighbours j of x(k) (exact on a periodic orbit, whose passes keep their
    phase), O(N) per sample whatever the library size. An exact search re-seeds them every
    ``reseed_every`` samples, when the gate trips, and when the tracked neighbourhood's mean
    squared radius exceeds 4 times the one at the last re-seed (its RMS radius has doubled).
    Tracking is an approximation of the exact search; this class implements both, as the
    kernel does, with the same decisions.

    **Two steps ahead** (:meth:`update2`, for ``output_delay = 1``): the same neighbours are
    fitted a second time, to their two-step successors d(j+2), with the same expansion point,
    ridge, prior and solver; the prediction of d(k+2) is that fit at x(k). d(j+2) is the
    successor of the library row after j's, or for the newest row the history sample of age
    w - 1 (so the Theiler window is at least one sample). The fallbacks are those of
    :meth:`update`: d(k) for both. (Iterating the one-step map instead, at
    x(k+1) = [d1, d(k+1-L), ...], was measured worse: on a delay-compensated paper closed loop
    an NRMSE of 0.079 against the realised d(k+2), where the direct fit has 0.044.)

    Parameters
    ----------
    params : AttractorParams
    Ts : float
        Sample time in s (converts ``tau`` and ``theiler`` to samples).
    """

    def __init__(self, params: AttractorParams, Ts: float):
        p = params.validate(Ts)
        numbers = p.run_numbers(Ts)
        self.params = p
        self.Ts = float(Ts)
        self.q, self.N = p.q, p.N
        self.lag = numbers.lag
        self.theiler = numbers.theiler
        self.reseed_every = numbers.reseed_every
        self.prior = np.zeros(self.q)
        self.prior[0] = numbers.prior
        self.gate2 = numbers.gate2  # gate^2 q: the gate on the mean squared distance / var(d)
        #: samples of history needed: d(k) back to d(k - 1 - theiler - (q - 1) lag)
        self.history_length = (self.q - 1) * self.lag + self.theiler + 2
        self.library = AttractorLibrary(self.q + 1, p.library_size)  # rows [x(j), d(j+1)]
        self.reset()

    def reset(self) -> None:
        """Forget everything: history, library, neighbours, statistics."""
        self.history = deque(maxlen=self.history_length)  # d(k), d(k-1), ...: newest first
        self.library.reset()
        self.neighbours = None  # row numbers of the current neighbours (None: none yet)
        self.countdown = 0  # samples until the tracking search re-seeds
        self.seed_radius2 = 0.0  # mean squared radius of the neighbourhood at the last re-seed
        self.moments = RunningMoments()
        self.ready = False
        self.gated = False

    # -- the per-sample path -------------------------------------------------------------
    def update(self, value: float) -> float:
        """Take d(k); return the prediction of d(k+1)."""
        return self.step(value, two_steps=False)[0]

    def update2(self, value: float) -> tuple[float, float]:
        """Take d(k); return the predictions of d(k+1) and d(k+2)."""
        return self.step(value, two_steps=True)

    def step(self, value: float, two_steps: bool) -> tuple[float, float]:
        """Record d(k) = ``value``; return (d_hat(k+1), d_hat(k+2)) (the second is d(k) unless
        ``two_steps``)."""
        d = float(value)
        self.record(d)
        if self.library.count < self.params.min_library:
            self.ready = False
            return d, d
        self.ready = True
        x = self.delay_vector(age=0)
        radius2 = self.find_neighbours(x)
        if self.gate2 > 0.0:
            limit = self.gate2 * self.moments.variance()
            if radius2 > limit and self.params.search != "exact":
                radius2 = self.find_neighbours(x, reseed=True)
            if radius2 > limit:
                self.gated = True
                return d, d
        self.gated = False
        return self.local_fit(x, two_steps)

    # -- embedding and library -----------------------------------------------------------
    def record(self, d: float) -> None:
        """Add d(k) to the history and the running moments; once the history is long enough,
        add the library row (x(j), d(j+1)) of j = k - 1 - theiler, whose successor is now known."""
        self.history.appendleft(d)
        self.moments.add(d)
        if len(self.history) == self.history_length:
            age = 1 + self.theiler  # j = k - age
            row = np.append(self.delay_vector(age), self.history[age - 1])
            self.library.append(row)

    def delay_vector(self, age: int) -> np.ndarray:
        """Eq. 2: x(k - age) = [d(k-age), d(k-age-L), ..., d(k-age-(q-1)L)], shape (q,)."""
        return np.array([self.history[age + r * self.lag] for r in range(self.q)])

    def find_neighbours(self, x: np.ndarray, reseed: bool = False) -> float:
        """Set :attr:`neighbours` to the N neighbours of ``x`` (exact search, or the tracked
        ones; see the class docstring) and return their mean squared distance from ``x``."""
        self.countdown -= 1
        track = not (self.params.search == "exact" or reseed or self.neighbours is None
                     or self.countdown <= 0)
        if not track:
            self.neighbours = self.nearest_rows(x)
            self.countdown = self.reseed_every
        else:
            self.neighbours = self.neighbours + 1  # the time-successors, always still kept
        X = self.library.get(self.neighbours)[:, :self.q]
        radius2 = float(np.mean(squared_distances(X, x)))
        if not track:
            self.seed_radius2 = radius2
        elif radius2 > 4.0 * self.seed_radius2:
            return self.find_neighbours(x, reseed=True)
        return radius2

    def nearest_rows(self, x: np.ndarray) -> np.ndarray:
        """Row numbers of the N rows kept nearest to ``x`` (Euclidean distance over the delay
        vector), nearest first. The tie rule, shared with the kernel (``exact_select``): among
        rows at equal distance the older row (the smaller row number) comes first, so it is
        the one kept when the tie straddles the N-th place."""
        numbers, rows = self.library.kept()
        distance2 = squared_distances(rows[:, :self.q], x)
        return numbers[np.lexsort((numbers, distance2))[:self.N]]

    def nearest_of_neighbours(self, X: np.ndarray, x: np.ndarray) -> int:
        """Index into :attr:`neighbours` of the one nearest to ``x`` (``X``: their delay vectors);
        among equal distances the older row (the tie rule of :meth:`nearest_rows`)."""
        d2 = squared_distances(X, x)
        tied = np.flatnonzero(d2 == d2.min())
        return int(tied[np.argmin(self.neighbours[tied])])

    def two_step_targets(self) -> np.ndarray:
        """d(j+2) of each neighbour row (x(j), d(j+1)): the successor stored in the next row, or
        for the newest row the history sample d(k + 1 - theiler)."""
        lib = self.library
        nxt = self.neighbours + 1
        newest = nxt >= lib.count
        targets = lib.get(np.where(newest, lib.count - 1, nxt))[:, self.q]
        targets[newest] = self.history[self.theiler - 1]
        return targets

    # -- the local fit (eq. 4) ------------------------------------------------------------
    def local_fit(self, x: np.ndarray, two_steps: bool) -> tuple[float, float]:
        """The predictions of d(k+1) (and with ``two_steps`` of d(k+2), else d(k)) from the
        affine fit on the current neighbours, at ``x`` = x(k)."""
        q = self.q
        rows = self.library.get(self.neighbours)  # [x(j), d(j+1)]
        if two_steps:
            rows = np.column_stack([rows, self.two_step_targets()])  # [x(j), d(j+1), d(j+2)]
        if self.params.expansion == "nearest":  # eq. 4 as printed: about the nearest x(j')
            point = rows[self.nearest_of_neighbours(rows[:, :q], x)]
        else:  # about the centroid (x_bar, d_bar)
            point = rows.mean(axis=0)
        Z = rows[:, :q] - point[:q]
        u = x - point[:q]
        d1 = point[q] + self.coefficients(Z, rows[:, q] - point[q]) @ u
        if not two_steps:
            return float(d1), float(x[0])
        d2 = point[q + 1] + self.coefficients(Z, rows[:, q + 1] - point[q + 1]) @ u
        return float(d1), float(d2)

    def coefficients(self, Z: np.ndarray, y: np.ndarray) -> np.ndarray:
        """The row ``a`` of the Jacobian: the ridge fit of ``y`` (N,) on ``Z`` (N, q), both
        relative to the expansion point, shrunk toward the prior with lam = ridge trace(Z^T Z)."""
        G = Z.T @ Z
        lam = self.params.ridge * np.trace(G)
        if self.params.solver == "normal":
            A = G + lam * np.eye(self.q)
            if well_conditioned(A):
                return np.linalg.solve(A, Z.T @ y + lam * self.prior)
        if lam > 0.0:  # the ridge as q extra rows of the least-squares system
            s = math.sqrt(lam)
            Z = np.vstack([Z, s * np.eye(self.q)])
            y = np.concatenate([y, s * self.prior])
        return np.linalg.lstsq(Z, y, rcond=None)[0]


def squared_distances(X: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``|X_i - x|^2`` for each row of ``X`` (n, q) from ``x`` (q,): shape (n,)."""
    diff = X - x
    return np.einsum("ij,ij->i", diff, diff)


def well_conditioned(A: np.ndarray) -> bool:
    """Whether the normal equations of the symmetric matrix ``A`` = G + lam I (q x q) are solved
    (else least squares is): for q <= 3, ``det A > 1e-14 prod(diag A)`` and ``det A > 1e-300``;
    for q > 3, A is finite, has a Cholesky factor L and ``(max L_ii / min L_ii)^2 <= 1e10``
    (a lower bound of cond(A)). The kernel's rule (``solve_shifted``), which uses closed forms for
    q <= 3."""
    if not np.all(np.isfinite(A)):
        return False
    if len(A) <= 3:
        det = np.linalg.det(A)
        return bool(det > 1e-14 * np.prod(np.diag(A)) and det > 1e-300)
    try:
        diag = np.diag(np.linalg.cholesky(A))
    except np.linalg.LinAlgError:
        return False
    return bool(diag.min() > 0.0 and (diag.max() / diag.min()) ** 2 <= _COND_LIMIT)


#: normal equations are solved only below this (estimated) condition number of G + lam I
_COND_LIMIT = 1e10


class RunningMoments:
    """Mean and population variance of the values added since construction (Welford)."""

    def __init__(self):
        self.n, self.mean, self.m2 = 0, 0.0, 0.0

    def add(self, v: float) -> None:
        self.n += 1
        delta = v - self.mean
        self.mean += delta / self.n
        self.m2 += delta * (v - self.mean)

    def variance(self) -> float:
        return self.m2 / self.n


class EvidenceBlend:
    """The fed-back value between the DOB estimate d(k) and a prediction p(k), by the evidence.

    The predicted increment r(k) = p(k) - d(k) is applied as its two-sample mean
    s(k) = (r(k) + r(k-1)) / 2 (zero gain at the Nyquist frequency: the observer loop, which
    has its least margin there when g Ts >= 1, sees the estimate's own gain 1 at that
    frequency whatever the predictor does), times a weight w(k) in [0, 1]:
    ``d_fb(k) = d(k) + w(k) s(k)``. The weight is the least-squares coefficient of the realised
    increment on the applied one, over exponentially weighted past samples:
    at sample k, with e = d(k) - d(k-1), ``C += alpha (e s(k-1) - C)``,
    ``V += alpha (s(k-1)^2 - V)``, ``w = clip(C / V, 0, 1)`` (0 while V = 0); ``alpha =
    1 - exp(-Ts / blend_time)``. Over the averaging time, the blend's squared one-step error
    against the next estimate is that of the estimate less C^2 / V: never larger (in the
    average the weight was fitted on), and the prediction's when it is exact (w = 1). A
    prediction that does no better than persistence gets w near 0, and the estimate is fed
    back. With :meth:`feed2` (``output_delay = 1``) the two-step prediction's increment is
    applied the same way with the same weight.

    Parameters
    ----------
    alpha : float
        Per-sample weight of the averages, in (0, 1] (:attr:`AttractorNumbers.blend_alpha`).
    """

    def __init__(self, alpha: float):
        self.alpha = float(alpha)
        self.reset()

    def reset(self) -> None:
        """Back to no evidence: weight 0, the estimate fed back."""
        self.C = self.V = self.w = 0.0
        self._d_prev = self._s_prev = self._r_prev = self._r2_prev = 0.0
        self._started = False

    def _weigh(self, v: float) -> None:
        if self._started:
            a = self.alpha
            e = v - self._d_prev
            s = self._s_prev
            self.C += a * (e * s - self.C)
            self.V += a * (s * s - self.V)
            w = self.C / self.V if self.V > 0.0 else 0.0
            self.w = 1.0 if w > 1.0 else (w if w > 0.0 else 0.0)
        self._started = True
        self._d_prev = v

    def feed(self, value: float, prediction: float) -> float:
        """The fed-back value for estimate d(k) = ``value`` and prediction p(k)."""
        v = float(value)
        self._weigh(v)
        r = prediction - v
        s = 0.5 * (r + self._r_prev)
        self._r_prev = r
        self._s_prev = s
        return v + self.w * s

    def feed2(self, value: float, p1: float, p2: float) -> tuple[float, float]:
        """:meth:`feed` for the one-step prediction ``p1`` and the same for the two-step one
        ``p2`` (its own two-sample mean, the same weight)."""
        d1 = self.feed(value, p1)
        v = float(value)
        r2 = p2 - v
        s2 = 0.5 * (r2 + self._r2_prev)
        self._r2_prev = r2
        return d1, v + self.w * s2


def make_predictor(kind: str, Ts: float, params: AttractorParams | None = None):
    """Build the predictor named ``kind`` (see the module docstring)."""
    if kind == "none":
        return NonePredictor()
    if kind == "estimate":
        return EstimatePredictor()
    if kind == "linear":
        return LinearPredictor()
    if kind == "attractor":
        return AttractorPredictor(params or AttractorParams(), Ts)
    if kind == "attractor_literal":
        return AttractorPredictor(literal_attractor_params(params), Ts)
    raise ParameterError("predictor", kind,
                         "one of none, estimate, linear, attractor, attractor_literal")


def predict_series(predictor, series, *, reset: bool = True) -> np.ndarray:
    """One-step predictions over a recorded series, through the online code path.

    Returns ``out`` of the same length, where ``out[k]`` is the prediction of
    ``series[k + 1]`` made after seeing ``series[: k + 1]`` (the last entry predicts beyond
    the series). With ``reset`` the predictor is reset first.
    """
    s = np.asarray(series, dtype=float)
    if s.ndim != 1:
        raise ParameterError("series", f"array of shape {s.shape}", "a one-dimensional series")
    if not np.all(np.isfinite(s)):
        bad = int(np.flatnonzero(~np.isfinite(s))[0])
        raise ParameterError("series", f"{s[bad]} at index {bad}", "finite numbers only")
    if reset:
        predictor.reset()
    update = predictor.update
    return np.array([update(v) for v in s.tolist()])
