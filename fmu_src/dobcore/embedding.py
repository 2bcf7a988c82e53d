"""Delay-coordinate embedding (eq. 2) and the bounded attractor library.

The delay vector of a scalar series d at sample k, dimension q, lag L samples, is
``x(k) = [d(k), d(k-L), ..., d(k-(q-1)L)]`` (newest first). The library holds past delay
vectors together with their successor d(k+1), in a ring buffer of fixed capacity, so memory is
bounded whatever the run length (:class:`AttractorLibrary`).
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

    Rows are ``[x_0, ..., x_{q-1}, successor]`` (``width = q + 1``), appended in time order and
    numbered from 0 in that order (the *row number*, which never changes). At most ``capacity``
    rows are kept, the newest: rows ``first .. count - 1``. Row number ``n`` is stored at
    ``rows[n % capacity]`` (a ring), so memory is ``capacity x width`` whatever the run length,
    and the time-successor of row ``n`` is row ``n + 1``.

    This is the specification's plain layout; the compiled kernel (``adob_kernel.c``,
    ``lib_append``) keeps the same rows in a linear array of twice the capacity, compacted
    when full, with the squared norms cached per row for its exact scan.

    Parameters
    ----------
    width : int
        Length of a row (q + 1).
    capacity : int
        Maximum number of rows kept.
    """

    __slots__ = ("width", "capacity", "rows", "count")

    def __init__(self, width: int, capacity: int):
        if int(capacity) != capacity or capacity < 1:
            raise ParameterError("library_size", capacity, "a whole number >= 1")
        self.width = int(width)
        self.capacity = int(capacity)
        self.rows = np.zeros((self.capacity, self.width))
        self.reset()

    def reset(self) -> None:
        self.rows.fill(0.0)
        self.count = 0  # rows ever appended; the newest is row number count - 1

    @property
    def first(self) -> int:
        """Row number of the oldest row kept."""
        return max(0, self.count - self.capacity)

    def __len__(self) -> int:
        return self.count - self.first

    def append(self, row) -> None:
        """Append one row (length ``width``) as row number ``count``; the oldest row is
        forgotten when ``capacity`` rows are kept already."""
        self.rows[self.count % self.capacity] = row
        self.count += 1

    def numbers(self) -> np.ndarray:
        """The row numbers kept, oldest first."""
        return np.arange(self.first, self.count)

    def get(self, numbers) -> np.ndarray:
        """The rows of the given row numbers (each kept), shape (len(numbers), width)."""
        numbers = np.asarray(numbers)
        if numbers.size and (numbers.min() < self.first or numbers.max() >= self.count):
            raise IndexError(f"row numbers {numbers.min()}..{numbers.max()} are not all kept "
                             f"(kept: {self.first}..{self.count - 1})")
        return self.rows[numbers % self.capacity]

    def kept(self) -> tuple[np.ndarray, np.ndarray]:
        """``(numbers, rows)`` of every row kept, in storage order (not time order): ``rows`` is a
        view of the storage, ``numbers[i]`` the row number of ``rows[i]``."""
        slots = np.arange(len(self))
        return self.first + (slots - self.first) % self.capacity, self.rows[:len(self)]

    def window(self) -> np.ndarray:
        """The rows kept, oldest first (a copy)."""
        return self.get(self.numbers())
