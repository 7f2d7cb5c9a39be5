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

from timesim.solvers import frequency_kernels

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
MAX_PANEL_VALUES = 1e8  # panels x points kept at most (0.8 GB of float32 sums)
NODES_PER_PANEL = RULE.shape[1]


def initial_panels(poles, w_max, *, band=None, kappa=8.0, n_bg=40.0):
    """Panel edges (rad/s) from the node density rho(w) described in the module doc.

    ``poles``: (w_k, gamma_k) pairs, peak centre and half-width (rad/s). Each adds
    kappa / sqrt((w - w_k)^2 + gamma_k^2) within 4 neighbour spacings of w_k (farther
    away its tail is smooth and the background resolves it). ``band``: optional
    (w_n, gamma_n) arrays of local resonances whose whole range is filled at
    kappa / gamma (used when the poles are not all known).
    """
    wk = np.array([p[0] for p in poles], float)
    gk = np.array([p[1] for p in poles], float)
    order = np.argsort(wk)
    wk, gk = wk[order], gk[order]
    lo = wk[0] if wk.size else w_max / 1e4
    w_b = 0.05 * lo
    gaps = np.diff(wk)
    if wk.size > 1:
        left = np.concatenate([[gaps[0]], gaps])
        right = np.concatenate([gaps, [gaps[-1]]])
        reach = 4.0 * np.maximum(np.maximum(left, right), gk)
    else:
        reach = np.full(wk.size, w_max)
    aux = [np.geomspace(w_b * 1e-3, w_max, 20000), [0.0]]
    for w0, g0, r0 in zip(wk, gk, reach):
        u = np.linspace(-np.arcsinh(r0 / g0), np.arcsinh(r0 / g0), 61)
        aux.append(w0 + g0 * np.sinh(u))
    if band is not None:
        aux.append(np.linspace(band[0].min(), band[0].max(), 4 * band[0].size))
    w = np.unique(np.clip(np.concatenate(aux), 0, w_max))
    rho = n_bg / np.sqrt(w ** 2 + w_b ** 2)
    # add each pole's truncated density on its window (sorted poles: windows via searchsorted)
    ia = np.searchsorted(w, wk - reach)
    ib = np.searchsorted(w, wk + reach)
    for a, b, w0, g0 in zip(ia, ib, wk, gk):
        rho[a:b] += kappa / np.sqrt((w[a:b] - w0) ** 2 + g0 ** 2)
    if band is not None:
        wr, g = band
        o = np.argsort(wr)
        wr, lg = wr[o], np.log(g[o])
        k = min(11, wr.size)  # running minimum of the half-width over neighbours
        pad = np.pad(lg, k // 2, mode="edge")
        lg_min = np.min(np.lib.stride_tricks.sliding_window_view(pad, k), axis=1)
        g_loc = np.exp(np.interp(w, wr, lg_min))
        dist = np.maximum(wr[0] - w, 0) + np.maximum(w - wr[-1], 0)
        rho += kappa / np.sqrt(g_loc ** 2 + dist ** 2)
    U = np.concatenate([[0.0], np.cumsum(0.5 * (rho[1:] + rho[:-1]) * np.diff(w))])
    n = max(4, int(np.ceil(U[-1] / NODES_PER_PANEL)))
    edges = np.interp(np.linspace(0, U[-1], n + 1), U, w)
    edges[0], edges[-1] = 0.0, w_max
    return edges


def integrate(args: frequency_kernels.FreqArgs, spectrum, edges, w_max, *, tol=1e-4,
              max_panels=None, tail_panels=8, max_rounds=40):
    """(integral (n_bm,) of S |H|^2 dw over [0, inf), rel_error (n_bm,), n_evaluations,
    panels): ``panels`` = (a, b, w_max), the final panel edges, for :func:`integrate_jvp`.

    Each round bisects every panel whose relative error exceeds an equal share of
    ``tol`` (tol / 2 / n_panels at the worst point); per-panel sums are kept in float32
    (enough to subtract a panel's share, 1e-7 of it, when it is bisected).
    """
    noise = frequency_kernels.NoiseFilter(spectrum.zeros, spectrum.poles, spectrum.gain2)
    n_bm = args.K.size
    chunk = max(16, int(2 ** 22 // max(n_bm, 1)))
    if max_panels is None:   # the kept per-panel sums cost 8 bytes per panel and point
        max_panels = max(10_000, int(MAX_PANEL_VALUES // max(n_bm, 1)))

    def evaluate(a, b, inv):
        K = np.empty((min(chunk, a.size), n_bm))   # float64 sums of one chunk of panels
        E = np.empty_like(K)
        Ks = np.empty((a.size, n_bm), np.float32)
        Es = np.empty((a.size, n_bm), np.float32)
        tot = np.zeros(n_bm)
        err = np.zeros(n_bm)
        for j in range(0, a.size, chunk):
            s = slice(j, j + chunk)
            k, e = K[:a[s].size], E[:a[s].size]
            frequency_kernels.panel_sums(a[s], b[s], inv, RULE, args, noise, k, e)
            tot += k.sum(axis=0)
            err += e.sum(axis=0)
            Ks[s], Es[s] = k, e
        return tot, err, Ks, Es

    if edges.size - 1 > max_panels:
        raise RuntimeError(f"mean-square quadrature: the initial grid needs {edges.size - 1} "
                           f"panels (limit {max_panels}, {8 * n_bm * (edges.size - 1) / 2**30:.1f} "
                           "GB of per-panel sums): some resonance is too narrow to resolve; the "
                           "model is near the edge of stability, or the pole search missed "
                           "modes and the band of local resonances was filled instead")
    t = np.linspace(0.0, 1.0, tail_panels + 1)
    total, err, _, _ = evaluate(t[:-1], t[1:], float(w_max))
    a, b = edges[:-1].copy(), edges[1:].copy()
    tot, e, K, E = evaluate(a, b, 0.0)
    total, err = total + tot, err + e
    n_eval = (a.size + tail_panels) * NODES_PER_PANEL
    for _ in range(max_rounds):
        with np.errstate(divide="ignore", invalid="ignore"):
            inv_total = np.where(total > 0, 1.0 / total, 0.0)
        rel = err * inv_total
        if rel.max() <= tol:
            break
        if a.size > max_panels:
            break
        score = (E * inv_total.astype(np.float32)).max(axis=1)
        split = score > 0.5 * tol / a.size
        total -= K[split].sum(axis=0, dtype=float)
        err -= E[split].sum(axis=0, dtype=float)
        mid = 0.5 * (a[split] + b[split])
        na, nb = np.concatenate([a[split], mid]), np.concatenate([mid, b[split]])
        tot, e, nK, nE = evaluate(na, nb, 0.0)
        n_eval += na.size * NODES_PER_PANEL
        total, err = total + tot, err + e
        keep = ~split
        a, b = np.concatenate([a[keep], na]), np.concatenate([b[keep], nb])
        K, E = np.concatenate([K[keep], nK]), np.concatenate([E[keep], nE])
    err = np.maximum(err, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.where(total > 0, err / total, 0.0)
    if rel.max() > tol:
        raise RuntimeError(f"mean-square quadrature: not converged with {a.size} panels "
                           f"(limit {max_panels}; rel. error estimate {rel.max():.2e} > tol "
                           f"{tol:.1e}); the system is probably at or beyond the edge of "
                           "stability")
    return total, rel, n_eval, (a, b, float(w_max))


def integrate_jvp(args: frequency_kernels.FreqArgs, spectrum, panels, V, *,
                  tail_panels=8) -> np.ndarray:
    """d/dC of the integral of :func:`integrate` along each column of ``V`` (n_bm, k), on
    the final panels of that integration: the exact derivative of its quadrature sum
    (Kronrod), with the resolution chosen for the integral itself. Shape (n_bm, k)."""
    a, b, w_max = panels
    V = np.ascontiguousarray(V, float)
    n_bm, k = V.shape
    noise = frequency_kernels.NoiseFilter(spectrum.zeros, spectrum.poles, spectrum.gain2)
    chunk = max(16, int(2 ** 22 // max(n_bm * k, 1)))
    total = np.zeros((n_bm, k))
    t = np.linspace(0.0, 1.0, tail_panels + 1)
    for pa, pb, inv in ((t[:-1], t[1:], w_max), (a, b, 0.0)):
        for j in range(0, pa.size, chunk):
            out = np.empty((min(chunk, pa.size - j), n_bm, k))
            frequency_kernels.panel_sums_jvp(pa[j:j + chunk], pb[j:j + chunk], inv, RULE,
                                             args, noise, V, out)
            total += out.sum(axis=0)
    return total
