"""How far two runs of one diagram are apart: the measure the backends' agreement is stated in.

``channel_difference(a, b)`` is the largest difference of any channel, at any record and member,
over that channel's size in the reference run ``b``:

    max over channels j of  max |a[.., j] - b[.., j]|  /  max(min(range_j, peak_j), tiny)

with range_j = max - min and peak_j = max |b[.., j]| over the run, and tiny the smallest normal
double.  The range is the channel's own scale (a depth of 0.2 m +- 1 mm is measured against the
1 mm it moves); the peak, where it is smaller, keeps the measure from ever being looser than a
difference relative to the largest value.  A channel that does not move must agree to the bit.
Records where both runs are NaN agree; a NaN in one of them only is an infinite difference."""
from __future__ import annotations

import warnings

import numpy as np

TINY = float(np.finfo(np.float64).tiny)


def channel_difference(a, b) -> float:
    """The measure of the module docstring; ``a`` and ``b`` are (records, [members,] channels)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"runs of different shapes: {a.shape} and {b.shape}")
    axes = tuple(range(b.ndim - 1))
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a channel NaN throughout: its size is tiny
        size = np.minimum(np.nanmax(b, axis=axes) - np.nanmin(b, axis=axes), np.nanmax(np.abs(b), axis=axes))
        diff = np.where(np.isnan(a) & np.isnan(b), 0.0, np.abs(a - b))
        diff = np.where(np.isnan(diff), np.inf, diff)
    size = np.where(np.isfinite(size), np.maximum(size, TINY), TINY)
    return float(np.max(diff / size)) if diff.size else 0.0

