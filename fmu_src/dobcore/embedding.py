"""Delay-coordinate embedding (eq. 2) and the bounded attractor library.

The delay vector of a scalar series d at sample k, dimension q, lag L samples, is
``x(k) = [d(k), d(k-L), ..., d(k-(q-1)L)]`` (newest first). The library holds past delay
vectors together with their successor d(k+1), in a ring buffer of fixed capacity, so memory is
bounded whatever the run length.
"""
from __future__ import annotations

import numpy as np

from .errors import ParameterError

__all__ = ["delay_embed", "AttractorLibrary"]


def delay_embed(x, q: int, lag: int) -> np.ndarray:
    """Delay vectors of a series.

    Parameters
    ----------
    x : array_like, shape (n,)
        The scalar series.
    q : int
        Embedding dimension, >= 1.
    lag : int
        Delay in samples, >= 1 (ignored when q == 1).

    Returns
    -------
    ndarray, shape (n - (q - 1) * lag, q)
        Row j is ``[x[t], x[t - lag], ..., x[t - (q - 1) lag]]`` with ``t = j + (q - 1) lag``.

    >>> delay_embed([0, 1, 2, 3, 4], 2, 2).tolist()
    [[2.0, 0.0], [3.0, 1.0], [4.0, 2.0]]
    """
    x = np.asarray(x, dtype=float)
    if x.ndim != 1:
        raise ParameterError("x", f"array of shape {x.shape}", "a one-dimensional series")
    if int(q) != q or q < 1:
        raise ParameterError("q", q, "a whole number >= 1")
    if q > 1 and (int(lag) != lag or lag < 1):
        raise ParameterError("lag", lag, "a whole number of samples >= 1")
    span = (q - 1) * lag
    if x.size <= span:
        raise ParameterError("x", f"series of {x.size} samples",
                             f"more than (q - 1) * lag = {span} samples for q = {q}, lag = {lag}")
    n = x.size - span
    cols = [x[span - i * lag: span - i * lag + n] for i in range(q)]
    return np.stack(cols, axis=1)


class AttractorLibrary:
    """Bounded library of past delay vectors with their successors.

    Rows are ``[x_0, ..., x_{q-1}, successor]`` (``width = q + 1``), appended in time order.
    At most ``capacity`` rows are kept (the newest). Storage is a linear array of twice the
    capacity: rows are written at increasing positions and, when the end is reached, the newest
    ``capacity`` rows are moved to the front once (amortised O(1) per row). The valid rows are
    always the contiguous slice ``rows[start:end]``, so a time-successor of the row at position
    p is at p + 1 and no modulo is needed on the per-sample path.

    With ``norm_cols = m > 0`` the library also keeps, in ``sq`` (aligned with ``rows``), the
    squared norm of the first m columns of each row, so that an exact neighbour scan needs one
    matrix-vector product instead of a pass over a temporary of the whole window
    (:meth:`squared_distances`).

    Parameters
    ----------
    width : int
        Length of a row (q + 1).
    capacity : int
        Maximum number of rows kept.
    norm_cols : int
        Number of leading columns whose squared norm is kept per row (0: none).
    """

    __slots__ = ("width", "capacity", "rows", "count", "start", "end", "norm_cols", "sq")

    def __init__(self, width: int, capacity: int, norm_cols: int = 0):
        if int(capacity) != capacity or capacity < 1:
            raise ParameterError("library_size", capacity, "a whole number >= 1")
        self.width = int(width)
        self.capacity = int(capacity)
        self.norm_cols = int(norm_cols)
        self.rows = np.zeros((2 * self.capacity, self.width))
        self.sq = np.zeros(2 * self.capacity) if self.norm_cols else None
        self.reset()

    def reset(self) -> None:
        self.rows.fill(0.0)
        if self.sq is not None:
            self.sq.fill(0.0)
        self.count = 0  # rows ever appended
        self.start = 0  # position of the oldest valid row
        self.end = 0    # one past the newest valid row

    def __len__(self) -> int:
        return self.end - self.start

    def append(self, row) -> bool:
        """Append one row (length ``width``). Returns True when the storage was compacted,
        i.e. every earlier position moved down by ``capacity``."""
        compacted = False
        if self.end == self.rows.shape[0]:
            cap = self.capacity
            self.rows[:cap] = self.rows[cap:]
            if self.sq is not None:
                self.sq[:cap] = self.sq[cap:]
            self.start -= cap
            self.end -= cap
            compacted = True
        self.rows[self.end] = row
        if self.sq is not None:
            sq = 0.0
            for v in row[:self.norm_cols]:
                sq += v * v
            self.sq[self.end] = sq
        self.end += 1
        self.count += 1
        if self.end - self.start > self.capacity:
            self.start += 1
        return compacted

    def window(self) -> np.ndarray:
        """The valid rows, oldest first (a view)."""
        return self.rows[self.start:self.end]

    def squared_distances(self, x: np.ndarray) -> np.ndarray:
        """Squared Euclidean distance from ``x`` (``norm_cols`` values) to the leading
        ``norm_cols`` columns of every valid row, oldest first:
        ``|r|^2 - 2 r.x + |x|^2`` (clipped at 0 against rounding)."""
        a, b = self.start, self.end
        d2 = self.rows[a:b, :self.norm_cols] @ (-2.0 * x)
        d2 += self.sq[a:b]
        d2 += float(x @ x)
        return np.maximum(d2, 0.0, out=d2)
