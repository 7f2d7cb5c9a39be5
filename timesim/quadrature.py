"""Adaptive Gauss-Kronrod quadrature of  <h_n^2> = (1/pi) int_0^inf S(w) |H_n(w)|^2 dw.

The integrand has resonance peaks of half-width ~ the net damping: localized
ones near w_res(x_n) (half-width gamma_n = xi_n |Xi_net(x_n, w_res)| / 2) and
collective (extended-mode) ones at w = Im(lambda) with half-width |Re(lambda)|,
both as narrow as ~0.1 rad/s against frequencies up to ~1e5 rad/s. A uniform or
log grid silently misses them, so the initial panels follow a node density

    rho(w) = n_bg / sqrt(w^2 + w_b^2)                       (log background)
           + kappa / gamma_loc(w)       on the band of local resonances
           + sum_k kappa / sqrt((w - w_k)^2 + gamma_k^2)    (given poles),

15 nodes per panel, and a tail panel maps [w_max, inf) to t = w_max / w in (0, 1].
Each panel gives a Kronrod (15-point) and an embedded Gauss (7-point) sum;
the error estimate is QUADPACK's, err = |K - G| scaled as (200 |K-G| / |K|)^1.5
(never above |K - G|). Panels are bisected, largest relative error first, until
max_n sum_p err_{p,n} / <h_n^2> <= tol; that estimate is returned as ``rel_error``.
"""
from __future__ import annotations

import numpy as np

from . import _freq

# Gauss-Kronrod 7-15 (QUADPACK qk15): positive nodes and weights.
_XGK = np.array([0.991455371120812639206854697526329, 0.949107912342758524526189684047851,
                 0.864864423359769072789712788640926, 0.741531185599394439863864773280788,
                 0.586087235467691130294144845693013, 0.405845151377397166906606412076961,
                 0.207784955007898467600689403773245, 0.0])
_WGK = np.array([0.022935322010529224963732008058970, 0.063092092629978553290700663189204,
                 0.104790010322250183839876322541518, 0.140653259715525918745189590510238,
                 0.169004726639267902826583426598550, 0.190350578064785409913256402421014,
                 0.204432940075298892414161999234649, 0.209482141084727828012999174891714])
_WG = np.array([0.129484966168869693270611432679082, 0.279705391489276667901467771423780,
                0.381830050505118944950369775488975, 0.417959183673469387755102040816327])


def _rule() -> np.ndarray:
    x = np.concatenate([-_XGK[:-1], _XGK[::-1]])
    wk = np.concatenate([_WGK[:-1], _WGK[::-1]])
    wg_half = np.zeros(8)
    wg_half[1::2] = _WG
    wg = np.concatenate([wg_half[:-1], wg_half[::-1]])
    return np.ascontiguousarray(np.array([x, wk, wg]))


RULE = _rule()
NODES_PER_PANEL = RULE.shape[1]


def _err_estimate(k, g):
    d = np.abs(k - g)
    with np.errstate(divide="ignore", invalid="ignore"):
        scaled = np.abs(k) * np.minimum(1.0, (200 * d / np.abs(k)) ** 1.5)
    return np.where(np.abs(k) > 0, np.minimum(scaled, d), d)


def initial_panels(w_res, gamma, poles, w_max, *, kappa=1.0, n_bg=40.0):
    """Panel edges (rad/s) from the node density rho(w) described in the module doc."""
    order = np.argsort(w_res)
    wr, lg = w_res[order], np.log(gamma[order])
    k = min(11, wr.size)  # running minimum of the half-width over neighbouring points
    pad = np.pad(lg, k // 2, mode="edge")
    lg_min = np.min(np.lib.stride_tricks.sliding_window_view(pad, k), axis=1)
    w_b = 0.05 * wr[0]
    aux = [np.geomspace(w_b * 1e-3, w_max, 20000), [0.0]]
    for wk, gk in poles:
        aux.append(wk + gk * np.sinh(np.linspace(-12, 12, 241)))
    aux.append(np.linspace(wr[0], wr[-1], 4 * wr.size))
    w = np.unique(np.clip(np.concatenate(aux), 0, w_max))
    rho = n_bg / np.sqrt(w ** 2 + w_b ** 2)
    g_loc = np.exp(np.interp(w, wr, lg_min))
    dist = np.maximum(wr[0] - w, 0) + np.maximum(w - wr[-1], 0)
    rho += kappa / np.sqrt(g_loc ** 2 + dist ** 2)
    for wk, gk in poles:
        rho += kappa / np.sqrt((w - wk) ** 2 + gk ** 2)
    U = np.concatenate([[0.0], np.cumsum(0.5 * (rho[1:] + rho[:-1]) * np.diff(w))])
    n = max(4, int(np.ceil(U[-1] / NODES_PER_PANEL)))
    edges = np.interp(np.linspace(0, U[-1], n + 1), U, w)
    edges[0], edges[-1] = 0.0, w_max
    return edges


def integrate(args: _freq.FreqArgs, spectrum, edges, w_max, *, tol=1e-4,
              max_panels=2_000_000, tail_panels=8):
    """(integral (M,) of S |H|^2 dw over [0, inf), rel_error (M,), n_evaluations)."""
    zeros, poles, gain2 = spectrum.zeros, spectrum.poles, spectrum.gain2
    M = args.K.size
    chunk = max(16, int(2 ** 23 // max(M, 1)))

    def evaluate(a, b, inv):
        K = np.empty((a.size, M))
        G = np.empty((a.size, M))
        for j in range(0, a.size, chunk):
            s = slice(j, j + chunk)
            _freq.panel_sums(a[s], b[s], inv, RULE, args, zeros, poles, gain2, K[s], G[s])
        return K, _err_estimate(K, G)

    t = np.linspace(0.0, 1.0, tail_panels + 1)
    tK, tE = evaluate(t[:-1], t[1:], float(w_max))
    a, b = edges[:-1].copy(), edges[1:].copy()
    K, E = evaluate(a, b, 0.0)
    total = K.sum(axis=0) + tK.sum(axis=0)
    err = E.sum(axis=0) + tE.sum(axis=0)
    n_eval = (a.size + tail_panels) * NODES_PER_PANEL
    keep = np.ones(a.size, bool)  # panels still held individually (K, E rows)
    while True:
        with np.errstate(divide="ignore", invalid="ignore"):
            rel = np.where(total > 0, err / total, 0.0)
        if rel.max() <= tol:
            break
        if a.size > max_panels:
            raise RuntimeError(f"mean-square quadrature: not converged with {a.size} panels "
                               f"(rel. error estimate {rel.max():.2e} > tol {tol:.1e}); the "
                               "system is probably at or beyond the edge of stability")
        score = (E / np.where(total > 0, total, np.inf)).max(axis=1)
        order = np.argsort(score)[::-1]
        csum = np.cumsum(score[order])
        excess = rel.max() - 0.5 * tol
        n_split = int(np.searchsorted(csum, excess) + 1)
        split = order[:min(n_split, order.size)]
        total -= K[split].sum(axis=0)
        err -= E[split].sum(axis=0)
        mid = 0.5 * (a[split] + b[split])
        na = np.concatenate([a[split], mid])
        nb = np.concatenate([mid, b[split]])
        nK, nE = evaluate(na, nb, 0.0)
        n_eval += na.size * NODES_PER_PANEL
        total += nK.sum(axis=0)
        err += nE.sum(axis=0)
        keep = np.ones(a.size, bool)
        keep[split] = False
        a = np.concatenate([a[keep], na])
        b = np.concatenate([b[keep], nb])
        K = np.concatenate([K[keep], nK])
        E = np.concatenate([E[keep], nE])
    err = np.maximum(err, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return total, np.where(total > 0, err / total, 0.0), n_eval
