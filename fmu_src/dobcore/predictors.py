"""One-step disturbance predictors behind one small protocol.

Every predictor has ``update(value) -> float``: it takes the newest DOB estimate d(k) and
returns its prediction of d(k+1); ``ready`` says whether the prediction is the predictor's own
(False while the attractor predictor is still falling back to the estimate); ``reset()``
returns it to its state after construction. ``update2(value) -> (d1, d2)`` is ``update`` that
also returns the prediction of d(k+2) (d1 as ``update`` computes it, to rounding): what a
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
    """Local linear ("Jacobian") prediction on the reconstructed attractor (eqs. 2 and 4).

    At sample k the delay vector ``x(k) = [d(k), d(k-L), ..., d(k-(q-1)L)]`` is compared with
    the library of past delay vectors whose successors are known and which are at least the
    Theiler window older than k. The N nearest are fitted by a regularised affine map
    ``d(j+1) ~ c + a . (x(j) - x_bar)``, expanded about their centroid (default) or about the
    nearest one (eq. 4 as printed); the prediction is ``c + a . (x(k) - x_bar)``. Only the first
    row of the Jacobian A_k of eq. 4 is needed: the other components of x(k+1) are known.

    The ridge term ``ridge * trace(G)`` (G the neighbours' centred scatter matrix) pulls ``a``
    toward persistence ``[1, 0, ..., 0]`` (or toward 0). A distance gate falls back to d(k)
    when the neighbours' RMS distance from x(k), per coordinate, exceeds ``gate`` times the
    global (since reset) standard deviation of d.

    Neighbour search: ``search="exact"`` scans the whole library every sample (O(n)). The
    default ``"tracking"`` follows the flow: the neighbours of x(k+1) are taken to be the
    time-successors of the neighbours of x(k) (exact for a periodic orbit, whose passes keep
    their phase), O(N) per sample whatever the library size; an exact scan re-seeds them every
    ``reseed_every`` samples, whenever the gate trips, and whenever the tracked neighbourhood's
    RMS radius has doubled since the last re-seed.

    Two steps ahead (:meth:`update2`): the same N neighbours x(j) are fitted a second time,
    to their two-step successors d(j+2) (the target of the library row after j's; for the newest
    row, d(j+2) from the history, which needs a Theiler window of at least one sample), with the
    same expansion, ridge, prior and solver; the prediction is that fit at x(k). The neighbour
    search, gate and fallback are those of :meth:`update`, so the state changes exactly as
    there; where the one-step prediction falls back to d(k), so does the two-step one. (Iterating
    the one-step map instead, at x(k+1) = [d1, d(k+1-L), ...], was measured worse: on a
    delay-compensated paper closed loop an NRMSE of 0.079 against the realised d(k+2), where the
    direct fit has 0.044, and 7.9 mrad of theta1 RMS error fed back instead of 0.45..1.85.)

    Parameters
    ----------
    params : AttractorParams
    Ts : float
        Sample time in s (converts ``tau`` and ``theiler`` to samples).
    """

    def __init__(self, params: AttractorParams, Ts: float):
        p = params.validate(Ts)
        self.params = p
        self.Ts = float(Ts)
        self.q, self.N = q, N = p.q, p.N
        num = p.run_numbers(Ts)
        self.lag = num.lag
        self.theiler = num.theiler
        self.span = (q - 1) * self.lag
        #: history length: d(k) back to d(k - 1 - theiler - span)
        self._H = self.span + self.theiler + 2
        self._xoff = [r * self.lag for r in range(q)]
        self._lib = AttractorLibrary(q + 1, p.library_size, norm_cols=q)  # rows [x(j), d(j+1)]
        self._reseed_every = num.reseed_every
        self._prior = num.prior
        self._ridge = p.ridge
        self._nearest = p.expansion == "nearest"
        self._exact = p.search == "exact"
        self._lstsq = p.solver == "lstsq"
        self._gate2 = num.gate2
        self._onesN = np.ones(N)
        self.reset()

    # -- state -------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget everything: history, library, neighbours, statistics."""
        self._hist = [0.0] * (2 * self._H)  # ring, mirrored: hist[i:i+H] newest first
        self._i = 0
        self._seen = 0
        self._lib.reset()
        self._tracked = None
        self._countdown = 0
        self._radius2 = 0.0
        self._mean = 0.0
        self._m2 = 0.0
        self.ready = False
        self.gated = False

    @property
    def library(self) -> AttractorLibrary:
        return self._lib

    # -- the per-sample path -------------------------------------------------------------
    def update(self, value: float) -> float:
        """Take d(k); return the prediction of d(k+1)."""
        return self._update(value, False)

    def update2(self, value: float) -> tuple[float, float]:
        """Take d(k); return the predictions of d(k+1) and d(k+2)."""
        return self._update(value, True)

    def _update(self, value: float, two: bool):
        v = float(value)
        H = self._H
        i = self._i - 1
        if i < 0:
            i = H - 1
        self._i = i
        hist = self._hist
        hist[i] = hist[i + H] = v
        n = self._seen = self._seen + 1
        delta = v - self._mean
        self._mean += delta / n
        self._m2 += delta * (v - self._mean)

        lib = self._lib
        if n >= H:  # x(k-1-w) and its successor d(k-w) are both known now
            j = i + 1 + self.theiler
            row = [hist[j + o] for o in self._xoff]
            row.append(hist[j - 1])
            if lib.append(row) and self._tracked is not None:
                self._tracked -= lib.capacity  # storage was compacted
        if lib.count < self.params.min_library:
            self.ready = False
            return (v, v) if two else v
        self.ready = True
        x = [hist[i + o] for o in self._xoff]
        fit = self._neighbours(x, False, two)
        if self._gate2 > 0.0:
            limit = self._gate2 * (self._m2 / n)
            if fit[0] > limit and not self._exact:
                fit = self._neighbours(x, True, two)
            if fit[0] > limit:
                self.gated = True
                return (v, v) if two else v
        self.gated = False
        return self._predict(fit, x, two)

    def _neighbours(self, x, reseed, two=False):
        """Find the N neighbours of ``x`` (list of q floats).

        Returns ``(radius2, D, r0, S, m)``: the neighbours' mean squared distance from x,
        their rows relative to the first neighbour's row ``r0`` (``D``, shape (N, q+1), with
        ``two`` (N, q+2): the two-step targets d(j+2) appended as a column), and, as nested
        lists, ``S = D^T D`` and ``m = sum of the rows of D``.
        """
        lib = self._lib
        self._countdown -= 1
        t = self._tracked
        N = self.N
        if self._exact or reseed or t is None or self._countdown <= 0:
            d2 = lib.squared_distances(np.array(x))
            sel = np.argpartition(d2, N - 1)[:N]
            t = self._tracked = sel + lib.start
            self._countdown = self._reseed_every
            fresh = True
        else:
            t += 1  # the time-successors of the last neighbours, always in the library
            fresh = False
        D = lib.rows.take(t, 0)
        if two:
            D = np.column_stack([D, self._two_step_targets(t)])
        r0 = D[0].tolist()
        D -= D[0]
        S = (D.T @ D).tolist()
        m = (self._onesN @ D).tolist()
        # mean squared distance from x: |D_j + r0 - x|^2 averaged over j, x columns only
        radius2 = 0.0
        for r in range(self.q):
            e = r0[r] - x[r]
            radius2 += S[r][r] / N + 2.0 * e * m[r] / N + e * e
        if fresh:
            self._radius2 = radius2
        elif radius2 > 4.0 * self._radius2:
            return self._neighbours(x, True, two)
        return radius2, D, r0, S, m

    def _two_step_targets(self, t):
        """d(j+2) of the library rows at positions ``t`` (rows x(j), d(j+1)): the target of the
        next row, which is x(j+1); the newest row's from the history (age Theiler window - 1)."""
        lib = self._lib
        nxt = t + 1
        y = lib.rows.take(np.minimum(nxt, lib.end - 1), 0)[:, self.q]
        y[nxt >= lib.end] = self._hist[self._i + self.theiler - 1]
        return y

    def _predict(self, fit, x, two=False):
        """Prediction of d(k+1) from the neighbours found by :meth:`_neighbours`; with ``two``
        (a fit with the two-step column) the pair (d1, d2), d2 the fit of d(j+2) at x."""
        radius2, D, r0, S, m = fit
        q, N = self.q, self.N
        if self._nearest:  # expand about the nearest neighbour (eq. 4 as printed)
            xa = np.asarray(x) - np.asarray(r0[:q])
            jn = int(np.argmin(((D[:, :q] - xa) ** 2).sum(axis=1)))
            c = D[jn].tolist()
            Z = D - D[jn]
            S = (Z.T @ Z).tolist()
        else:  # about the centroid: S - N c c^T is the centred scatter
            c = [mr / N for mr in m]
            w = len(c)  # q + 1, or q + 2 with the two-step column
            for r in range(w):
                cr = c[r] * N
                Sr = S[r]
                for s in range(w):
                    Sr[s] -= cr * c[s]
        # the query relative to the expansion point
        u = [x[r] - r0[r] - c[r] for r in range(q)]
        base = r0[q] + c[q]
        a = self._coefficients(S, D, c, q)
        for r in range(q):
            base += a[r] * u[r]
        if not two:
            return base
        d2 = r0[q + 1] + c[q + 1]
        a = self._coefficients(S, D, c, q + 1)
        for r in range(q):
            d2 += a[r] * u[r]
        return base, d2

    def _coefficients(self, S, D, c, col):
        """The fit coefficients of target column ``col`` (q: d(j+1); q + 1: d(j+2))."""
        q = self.q
        if self._lstsq:
            return self._solve_lstsq(D, c, col)
        lam = self._ridge * sum(S[r][r] for r in range(q))
        a = _solve_shifted(S, q, lam, self._prior, col)
        if a is None:
            a = self._solve_lstsq(D, c, col)
        return a

    def _solve_lstsq(self, D, c, col=None):
        """The regularised fit by SVD least squares (for ill-conditioned neighbourhoods), of
        target column ``col`` (default q)."""
        q = self.q
        Z = D - np.asarray(c)
        A, y = Z[:, :q], Z[:, q if col is None else col]
        lam = self._ridge * float(np.einsum("ij,ij->", A, A))
        if lam > 0:
            s = math.sqrt(lam)
            prior = np.zeros(q)
            prior[0] = self._prior
            A = np.vstack([A, s * np.eye(q)])
            y = np.concatenate([y, s * prior])
        return np.linalg.lstsq(A, y, rcond=None)[0].tolist()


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


def _solve_shifted(S, q, lam, prior, col=None):
    """Solve ``(G + lam I) a = r + lam * prior * e1`` for the fit coefficients ``a``.

    ``S`` is the (q+1) x (q+1) centred scatter matrix of ``[x, successor]`` as nested lists
    (or (q+2) x (q+2) with the two-step successor): ``G = S[:q][:q]``, ``r = S[:q][col]``
    (``col`` default q). Closed form for q <= 3 (on the hot path a numpy call
    costs more than the arithmetic), numpy otherwise. Returns None when the matrix is singular
    to working precision (the caller then uses least squares).
    """
    col = q if col is None else col
    if q == 1:
        g = S[0][0] + lam
        if g <= 1e-300:
            return None
        return [(S[0][col] + lam * prior) / g]
    if q == 2:
        a00, a01, a11 = S[0][0] + lam, S[0][1], S[1][1] + lam
        b0, b1 = S[0][col] + lam * prior, S[1][col]
        det = a00 * a11 - a01 * a01
        if det <= 1e-14 * a00 * a11 or det <= 1e-300:
            return None
        return [(a11 * b0 - a01 * b1) / det, (a00 * b1 - a01 * b0) / det]
    if q == 3:
        S0, S1, S2 = S[0], S[1], S[2]
        a00, a01, a02 = S0[0] + lam, S0[1], S0[2]
        a11, a12, a22 = S1[1] + lam, S1[2], S2[2] + lam
        b0, b1, b2 = S0[col] + lam * prior, S1[col], S2[col]
        c00 = a11 * a22 - a12 * a12
        c01 = a02 * a12 - a01 * a22
        c02 = a01 * a12 - a02 * a11
        det = a00 * c00 + a01 * c01 + a02 * c02
        if det <= 1e-14 * a00 * a11 * a22 or det <= 1e-300:
            return None
        c11 = a00 * a22 - a02 * a02
        c12 = a01 * a02 - a00 * a12
        c22 = a00 * a11 - a01 * a01
        return [(c00 * b0 + c01 * b1 + c02 * b2) / det,
                (c01 * b0 + c11 * b1 + c12 * b2) / det,
                (c02 * b0 + c12 * b1 + c22 * b2) / det]
    A = np.array(S)
    G = A[:q, :q] + lam * np.eye(q)
    b = A[:q, col].copy()
    b[0] += lam * prior
    if not np.all(np.isfinite(G)):
        return None
    # conditioning from the Cholesky factor, far cheaper than np.linalg.cond (an SVD):
    # cond(G) = cond(L)^2 >= (max l_ii / min l_ii)^2, so a ratio above the bound proves G too
    # ill-conditioned for the normal equations; a factorisation that fails proves it singular
    try:
        dL = np.linalg.cholesky(G).diagonal()
    except np.linalg.LinAlgError:
        return None
    lo = dL.min()
    if not lo > 0.0 or (dL.max() / lo) ** 2 > _COND_LIMIT:
        return None
    return np.linalg.solve(G, b).tolist()


#: normal equations are solved only below this (estimated) condition number of G; above it
#: the SVD least squares of :meth:`AttractorPredictor._solve_lstsq` is used
_COND_LIMIT = 1e10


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
