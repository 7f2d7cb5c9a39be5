"""Batch-means statistics of a time-domain run (:mod:`timesim.timedomain.run`).

Method: docs/numerics.md (11. Run loop, statistics, blow-up, "Statistics")."""
from __future__ import annotations

import numpy as np


def batch_statistics(bsum, bsq, n_b: int, total_h2, n_total: int, h2_sum, n_sum: int):
    """(mean_square (N-1,), stderr (N-1,), per-member mean (N-1, M)), m^2, from the
    accumulators: bsum/bsq = sums of the batch means and of their squares per point and
    member (N-1, M); total_h2 (N-1, M) = sum of h^2 over the n_total steps of the full
    batches, h2_sum over the n_sum steps of the current, partial one."""
    n = n_total + n_sum
    with np.errstate(invalid="ignore", divide="ignore"):
        member = (total_h2 + h2_sum) / n if n > 0 else np.full_like(total_h2, np.nan)
        mean = member.mean(axis=1)
        k = n_b * bsum.shape[1]
        if k >= 2:
            mu = bsum.sum(axis=1) / k
            var = np.maximum(bsq.sum(axis=1) / k - mu * mu, 0.0) * (k / (k - 1))
            err = np.sqrt(var / k)
        else:
            err = np.full(mean.shape, np.nan)
    return mean, err, member


R1_MAX = 0.9   # largest batch lag-1 autocorrelation used in the AR(1) correction


def batch_lag1(B) -> np.ndarray:
    """Lag-1 autocorrelation of the batch means B (n_b, N-1, M) per point, averaged over
    members (NaN with fewer than 4 batches)."""
    if B.shape[0] < 4:
        return np.full(B.shape[1], np.nan)
    d = B - B.mean(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.nanmean((d[1:] * d[:-1]).sum(axis=0) / (d * d).sum(axis=0), axis=1)


def ar1_stderr(stderr, r1) -> np.ndarray:
    """The batch-means standard error corrected for correlated batches:
    stderr x sqrt((1 + r1)/(1 - r1)), r1 (from :func:`batch_lag1`) clipped to [0, R1_MAX]."""
    r = np.clip(r1, 0.0, R1_MAX)
    return stderr * np.sqrt((1 + r) / (1 - r))
