"""Time series reduced to what a figure can show: a min/max envelope per pixel column.

A 150 s run recorded every 10 ms has 15 001 samples per curve; a figure is 880 pixels wide.
:func:`envelope` keeps, for each of ``buckets`` equal slices of the time axis, the first,
the last, the smallest and the largest sample (the "M4" reduction of Jugel et al., *M4: a
visualization-oriented time series data aggregation*, VLDB 2014): the polyline through them
covers the same pixels of each column as the polyline through every sample, so peaks and
the drawn extent are kept, and the autoscaled limits are unchanged.  Gaps (non-finite
values) stay gaps.

This module imports neither matplotlib nor the simulator.
"""

from __future__ import annotations

import numpy as np

__all__ = ["envelope", "run_ends"]


def envelope(x: np.ndarray, y: np.ndarray, buckets: int) -> tuple[np.ndarray, np.ndarray]:
    """The samples of ``y(x)`` a plot ``buckets`` pixels wide needs.

    Parameters
    ----------
    x : ndarray, shape (n,)
        Abscissae (time [s]), non-decreasing and finite; otherwise nothing is removed.
    y : ndarray, shape (n,)
        Values; NaN or infinite values are gaps in the drawn line.
    buckets : int
        Number of equal slices of ``[x[0], x[-1]]``: the pixel width of the figure (each
        slice is then at most one pixel column of the axes).

    Returns
    -------
    x, y : ndarray, shape (k,)
        With ``n <= buckets`` (no more samples than pixels) the inputs themselves.
        Otherwise, in the original order, the first, last, smallest and largest sample of
        each run of finite values within a slice, and the first sample of each run of
        non-finite values (so a gap stays a gap): ``k <= 4 * buckets + 5 * gaps``.
    """
    x = np.asarray(x)
    y = np.asarray(y)
    n = x.size
    if n <= buckets or buckets < 1:
        return x, y
    span = float(x[-1] - x[0])
    if not (span > 0.0 and np.all(np.isfinite(x)) and np.all(np.diff(x) >= 0.0)):
        return x, y
    bucket = np.minimum(((x - x[0]) * (buckets / span)).astype(np.int64), buckets - 1)
    finite = np.isfinite(y)
    # Groups: consecutive samples in one slice with the same finiteness (x is sorted, so
    # a slice is one contiguous range).
    new = np.empty(n, dtype=bool)
    new[0] = True
    np.not_equal(bucket[1:], bucket[:-1], out=new[1:])
    new[1:] |= finite[1:] != finite[:-1]
    first = np.flatnonzero(new)
    last = np.r_[first[1:], n] - 1
    group = np.cumsum(new) - 1
    # Within each group, the samples by value (stable: ties keep the earliest as minimum
    # and the latest as maximum); a group's sorted samples start at its first index.
    by_value = np.lexsort((np.where(finite, y, 0.0), group))
    smallest, largest = by_value[first], by_value[last]
    ok = finite[first]
    keep = np.unique(np.concatenate([first, last[ok], smallest[ok], largest[ok]]))
    return x[keep], y[keep]


def run_ends(x: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The ends of the runs of ``mask``, as ``fill_between(x, ..., where=...)`` arguments.

    ``fill_between`` with a constant band fills, for each run of true ``mask`` values, the
    rectangle from its first to its last abscissa; the samples returned (each run's first
    and last, then one false sample before the next run) give the same rectangles.

    Parameters
    ----------
    x : ndarray, shape (n,)
        Abscissae.
    mask : ndarray of bool, shape (n,)

    Returns
    -------
    x, where : ndarray, shape (3 * runs,)
    """
    mask = np.asarray(mask, dtype=bool)
    x = np.asarray(x)
    before = np.r_[False, mask[:-1]]
    after = np.r_[mask[1:], False]
    starts = np.flatnonzero(mask & ~before)
    ends = np.flatnonzero(mask & ~after)
    gap = np.minimum(ends + 1, x.size - 1)
    xs = np.column_stack([x[starts], x[ends], x[gap]]).reshape(-1)
    where = np.tile([True, True, False], starts.size)
    return xs, where
