"""numpy's median and set operations as handeye uses them, without loading ``numpy.ma``.

``np.median``, ``np.percentile``, ``np.unique`` and ``np.setdiff1d`` check their input for a
masked array, which imports ``numpy.ma`` on first use: 8-25 ms of a fresh process, a
twentieth of a 20-image ``handeye solve`` (benchmarks/RESULTS.md). handeye's arrays are
never masked; these give the same numbers, bit for bit, on plain arrays.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray


def median(values: ArrayLike, axis: int | None = None) -> np.floating | NDArray[np.floating]:
    """``np.median(values, axis)`` of a float array, the same numbers (NaN where a NaN is).

    The same steps as numpy's: a partition at the middle element(s) and at the last one (a
    NaN goes last), the mean of the middle one or two, NaN where the last element is NaN.
    An empty array gives NaN as numpy's does (with its RuntimeWarning).
    """
    a = np.asanyarray(values)
    if axis is None:
        a = a.ravel()
        axis = 0
    size = a.shape[axis]
    if size == 0:
        return np.mean(a, axis=axis)
    half = size // 2
    kth = [half - 1, half] if size % 2 == 0 else [(size - 1) // 2]
    inexact = np.issubdtype(a.dtype, np.inexact)
    part = np.partition(a, [*kth, -1] if inexact else kth, axis=axis)
    indexer = [slice(None)] * part.ndim
    indexer[axis] = slice(half, half + 1) if size % 2 == 1 else slice(half - 1, half + 1)
    out = np.mean(part[tuple(indexer)], axis=axis)
    if inexact:
        nan = np.isnan(np.take(part, -1, axis=axis))
        if nan.any():
            if np.ndim(out) == 0:
                return np.float64(np.nan) if out.dtype == np.float64 else out.dtype.type(np.nan)
            out = np.where(nan, np.nan, out).astype(out.dtype, copy=False)
    return out


def distinct_sorted(values: ArrayLike) -> NDArray[np.int64]:
    """``np.unique`` of integers: the distinct values in increasing order (int64)."""
    a = np.sort(np.asarray(values, dtype=np.int64).ravel())
    if a.size == 0:
        return a
    return a[np.concatenate(([True], a[1:] != a[:-1]))]


def index_mask(count: int, indices: ArrayLike) -> NDArray[np.bool_]:
    """``np.isin(np.arange(count), indices)``: (count,) True at ``indices``, without np.isin's sort.

    Index it by an array of indices (``index_mask(n, held)[image_of_corner]``) for the
    membership of each of its entries.
    """
    mask = np.zeros(count, dtype=bool)
    mask[np.asarray(indices, dtype=np.int64)] = True
    return mask


def complement(count: int, indices: ArrayLike) -> NDArray[np.int64]:
    """``np.setdiff1d(np.arange(count), indices)``: the indices of 0 .. count-1 not in ``indices``, increasing."""
    return np.flatnonzero(~index_mask(count, indices))
