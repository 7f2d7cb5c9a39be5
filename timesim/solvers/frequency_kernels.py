"""Numba kernels of the frequency-domain solver (plain arrays; no validation, no I/O).

Per frequency w the unknowns are the pressures p_0..p_{N-1} (p_N = 0):

    (Z_n is the box impedance of kernels.py, or the Neely-Kim element's when ``tm`` is set)
    OW row (scaled by a_bm / (sigma_ow a_ow w_ow^2)):
        (Z_ow - w^2 / (sigma_ow a_ow)) p_0 - Z_ow p_1 = w^2 G_me P_ec / (sigma_ow a_ow),
        Z_ow = w_ow^2 - w^2 + i xi_ow w;
    BM rows n = 1..N-1 (multiplied by sigma_bm Z_n, so that the entries have no poles):
        a_bm sigma_bm Z_n (p_{n-1} + p_{n+1}) + (w^2 - 2 a_bm sigma_bm Z_n) p_n = 0.

The OW row follows from sigma_ow Z_ow d = p_0 + G_me P_ec and the fluid condition
-w^2 d = a_ow (p_1 - p_0); then h_n = p_n / (sigma_bm Z_n), d = (p_0 + G_me P_ec)/(sigma_ow Z_ow).
The system is solved by Gaussian elimination with partial pivoting (LAPACK gtsv's
algorithm): it is not diagonally dominant near the resonances. Solves run J
frequencies at once (arrays of shape (row, J)): the row recurrences are sequential
and latency-bound, the J columns independent, so they pipeline (measured at N = 1000:
factor and substitute 2x faster than one frequency at a time).
Its determinant vanishes exactly at w = -i lambda for the eigenvalues lambda of J,
which ``newton_roots`` uses to find them in O(N) per evaluation.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import prange

from timesim.jit import jit, jit_parallel
from timesim.model import kernels
from timesim.model.noise import filter_gain2

g_parts = jit(inline="always")(kernels.g_parts)
z_of_g = jit(inline="always")(kernels.z_of_g)


@jit(inline="always")
def g_point(w, n, c, r, scale, dscale):
    """g~(x_n, w) (1/s^3): :func:`timesim.model.kernels.g_parts`, jitted."""
    re, im = g_parts(w, n, c, r, scale, dscale)
    return complex(re, im)


@jit(inline="always")
def z_point(w, n, K, xi, C, c, r, scale, dscale):
    """Z(x_n, w) (1/s^2): the formulas of :mod:`timesim.model.kernels`, jitted."""
    return z_of_g(w, n, K, xi, C, g_point(w, n, c, r, scale, dscale))


class FreqArgs(NamedTuple):
    """The model as the frequency kernels read it (plain arrays, SI)."""
    K: np.ndarray
    xi: np.ndarray
    C: np.ndarray
    c: np.ndarray
    r: np.ndarray
    scale: np.ndarray
    dscale: np.ndarray
    mech: np.ndarray  # a_bm, sigma_bm, a_ow, sigma_ow, xi_ow, w_ow, G_me
    tm: np.ndarray    # (10, n_bm) Neely-Kim element (element.TM_ROWS); (0, n_bm): box


class NoiseFilter(NamedTuple):
    """The ear-canal noise's shaping filter |F(iw)|^2 (model.noise.NoiseSpectrum)."""

    zeros: np.ndarray  # rad/s
    poles: np.ndarray  # rad/s
    gain2: float


class Workspace(NamedTuple):
    """Arrays of J simultaneous solves, each (row, J): the tridiagonal factors, the
    right-hand side (pressures after the solve), Z_n, and d_ow per Pa (J,)."""

    lower: np.ndarray
    diag: np.ndarray
    upper: np.ndarray
    rhs: np.ndarray
    du2: np.ndarray
    piv: np.ndarray
    z: np.ndarray
    ow: np.ndarray


def freq_args(model) -> FreqArgs:
    """The :class:`FreqArgs` of a designed model (any family)."""
    t = model.terms
    mech = np.array([model.a_bm, model.sigma_bm, model.a_ow, model.sigma_ow, model.xi_ow,
                     model.w_ow, model.G_me])
    return FreqArgs(model.K, model.xi, model.C, t.c, t.r, t.scale, t.dscale, mech, model.tm)


@jit(inline="always")
def _nk_point(w, n, tm, gamma):
    """Neely-Kim Z_n(w) = P / (sigma_bm xi_b) (1/s^2) from the scaled profiles tm
    (timesim.model.neely_kim.element.impedance_from is the same formula in NumPy)."""
    s = 1j * w
    z1 = tm[0, n] + tm[1, n] * s + tm[2, n] * s * s
    z2 = tm[3, n] + tm[4, n] * s + tm[5, n] * s * s
    z3 = tm[6, n] + tm[7, n] * s
    z4 = tm[8, n] + tm[9, n] * s
    return z1 + z2 * (z3 - gamma[n] * z4) / (z2 + z3)


@jit(inline="always")
def _z_ow(w, mech):
    """Oval-window impedance w_ow^2 - w^2 + i xi_ow w (1/s^2)."""
    return mech[5] * mech[5] - w * w + 1j * mech[4] * w


@jit
def _assemble(w, args, lower, diag, upper, rhs, z):
    """Fill the J tridiagonal systems at the frequencies w (J,) (P_ec = 1 Pa), column j
    of each (row, J) array for w[j]; z receives Z_n."""
    a, sig, a_ow, sig_ow, w_ow, G = (args.mech[0], args.mech[1], args.mech[2],
                                     args.mech[3], args.mech[5], args.mech[6])
    N, J = args.K.size + 1, w.size
    s0 = a / (sig_ow * a_ow * w_ow * w_ow)
    for j in range(J):
        z_ow = _z_ow(w[j], args.mech)
        diag[0, j] = s0 * (z_ow - w[j] * w[j] / (sig_ow * a_ow))
        upper[0, j] = -s0 * z_ow
        rhs[0, j] = s0 * w[j] * w[j] * G / (sig_ow * a_ow)
    nk = args.tm.shape[0] > 0
    for n in range(1, N):
        for j in range(J):
            if nk:
                z[n - 1, j] = _nk_point(w[j], n - 1, args.tm, args.C)
            else:
                z[n - 1, j] = z_point(w[j], n - 1, args.K, args.xi, args.C, args.c,
                                       args.r, args.scale, args.dscale)
        for j in range(J):
            off = a * sig * z[n - 1, j]
            lower[n - 1, j] = off
            diag[n, j] = w[j] * w[j] - 2.0 * off
            if n < N - 1:
                upper[n, j] = off
            rhs[n, j] = 0.0


@jit(inline="always")
def _inv(z):
    """1 / z in real arithmetic (numba's complex division is slow)."""
    d = z.real * z.real + z.imag * z.imag
    return complex(z.real / d, -z.imag / d)


@jit
def _factor_tridiagonal(lower, diag, upper, du2, piv):
    """LU with partial pivoting in place, for J systems at once (columns of the (row, J)
    arrays; the row recurrences are sequential, the J columns are independent and
    pipeline): U in (diag, upper, du2) with its diagonal stored inverted (1 / U_kk),
    the multipliers in lower, the row swaps in piv (1 where rows k, k+1 were swapped)."""
    n, J = diag.shape
    for k in range(n - 1):
        for j in range(J):
            du2[k, j] = 0.0
            d, lo = diag[k, j], lower[k, j]
            if abs(d.real) + abs(d.imag) >= abs(lo.real) + abs(lo.imag):
                piv[k, j] = 0
                inv = _inv(d)
                m = lo * inv
                diag[k + 1, j] -= m * upper[k, j]
            else:
                piv[k, j] = 1
                inv = _inv(lo)
                m = d * inv
                t = diag[k + 1, j]
                diag[k + 1, j] = upper[k, j] - m * t
                if k < n - 2:
                    du2[k, j] = upper[k + 1, j]
                    upper[k + 1, j] = -m * upper[k + 1, j]
                upper[k, j] = t
            diag[k, j] = inv
            lower[k, j] = m
    for j in range(J):
        diag[n - 1, j] = _inv(diag[n - 1, j])


@jit
def _substitute(lower, diag, upper, du2, piv, rhs):
    """Solve the J systems in place (solutions in the columns of rhs) with the factors
    of ``_factor_tridiagonal``."""
    n, J = diag.shape
    for k in range(n - 1):
        for j in range(J):
            if piv[k, j]:
                t = rhs[k, j]
                rhs[k, j] = rhs[k + 1, j]
                rhs[k + 1, j] = t
            rhs[k + 1, j] -= lower[k, j] * rhs[k, j]
    for j in range(J):
        rhs[n - 1, j] *= diag[n - 1, j]
        if n > 1:
            rhs[n - 2, j] = (rhs[n - 2, j] - upper[n - 2, j] * rhs[n - 1, j]) * diag[n - 2, j]
    for k in range(n - 3, -1, -1):
        for j in range(J):
            rhs[k, j] = (rhs[k, j] - upper[k, j] * rhs[k + 1, j]
                         - du2[k, j] * rhs[k + 2, j]) * diag[k, j]


@jit
def _solve_at(w, args, ws):
    """Pressures (in the columns of ws.rhs) and Z_n (in ws.z) at the J frequencies w,
    the factors kept for ``_substitute``; ws.ow receives d_ow per Pa of P_ec."""
    lower, diag, upper, rhs, du2, piv, z, ow = ws
    _assemble(w, args, lower, diag, upper, rhs, z)
    _factor_tridiagonal(lower, diag, upper, du2, piv)
    _substitute(lower, diag, upper, du2, piv, rhs)
    for j in range(w.size):
        ow[j] = (rhs[0, j] + args.mech[6]) / (args.mech[3] * _z_ow(w[j], args.mech))


@jit
def _workspace(N, J):
    """The :class:`Workspace` of J simultaneous solves of N rows (per thread)."""
    c = np.complex128
    return Workspace(np.empty((N - 1, J), c), np.empty((N, J), c), np.empty((N - 1, J), c),
                     np.empty((N, J), c), np.empty((N, J), c), np.empty((N, J), np.int8),
                     np.empty((N - 1, J), c), np.empty(J, c))


BATCH = 8  # frequencies solved together by ``transfer``


@jit_parallel
def transfer(omega, args, h_out, ow_out):
    """h_n / P_ec (m/Pa) into h_out (n_w, n_bm) and d_ow / P_ec into ow_out (n_w,)."""
    N = args.K.size + 1
    sig = args.mech[1]
    for b in prange((omega.size + BATCH - 1) // BATCH):
        i0 = b * BATCH
        w = omega[i0:min(i0 + BATCH, omega.size)]
        ws = _workspace(N, w.size)
        _solve_at(w, args, ws)
        rhs, z, ow = ws.rhs, ws.z, ws.ow
        for j in range(w.size):
            ow_out[i0 + j] = ow[j]
            for n in range(N - 1):
                h_out[i0 + j, n] = rhs[n + 1, j] * _inv(sig * z[n, j])


@jit(inline="always")
def _node(a, b, x, inv):
    """(w, dw/dx) at rule point x in [-1, 1] of panel [a, b]; with inv > 0 the panel
    variable is t and w = inv / t (the tail [inv, inf))."""
    half = 0.5 * (b - a)
    w = 0.5 * (b + a) + half * x
    s = half
    if inv > 0:
        s *= inv / (w * w)
        w = inv / w
    return w, s


@jit
def _panel_nodes(a, b, inv, rule, noise, w, s):
    """Nodes w (rad/s) of panel [a, b] and their weights' common factor s = dw/dx |F|^2."""
    zeros, poles, gain2 = noise
    for j in range(rule.shape[1]):
        w[j], s[j] = _node(a, b, rule[0, j], inv)
        s[j] *= filter_gain2(w[j], zeros, poles, gain2)


@jit_parallel
def panel_sums(a, b, inv, rule, args, noise, k_out, e_out):
    """Per panel [a_p, b_p]: the Kronrod sum K of |F(iw)|^2 |H_n(w)|^2 dw and its error
    estimate (QUADPACK's: d = |K - G| against the embedded Gauss sum G, scaled as
    |K| min(1, (200 d / |K|)^1.5), never above d).

    rule (3, 15): nodes in [-1, 1], Kronrod weights, Gauss weights (0 off the Gauss
    nodes). With inv > 0 the panel variable is t and w = inv / t (dw = inv dt / t^2),
    for the tail [inv, inf). ``noise``: the :class:`NoiseFilter`. k_out, e_out have
    shape (n_panels, n_bm). The 15 nodes of a panel are solved together.
    """
    N, J = args.K.size + 1, rule.shape[1]
    sig = args.mech[1]
    for p in prange(a.size):
        ws = _workspace(N, J)
        w, s = np.empty(J), np.empty(J)
        _panel_nodes(a[p], b[p], inv, rule, noise, w, s)
        for j in range(J):
            s[j] /= sig * sig
        _solve_at(w, args, ws)
        rhs, z = ws.rhs, ws.z
        for n in range(N - 1):
            kn, gn = 0.0, 0.0
            for j in range(J):  # |h_n|^2 = |p_n|^2 / (sigma |Z_n|)^2
                pn, zn = rhs[n + 1, j], z[n, j]
                v = s[j] * (pn.real * pn.real + pn.imag * pn.imag) / (
                    zn.real * zn.real + zn.imag * zn.imag)
                kn += rule[1, j] * v
                gn += rule[2, j] * v
            d = abs(kn - gn)
            if kn > 0.0:
                d = min(d, kn * min(1.0, (200.0 * d / kn) ** 1.5))
            k_out[p, n] = kn
            e_out[p, n] = d


@jit_parallel
def panel_sums_jvp(a, b, inv, rule, args, noise, V, out):
    """Per panel: Kronrod sums of d/dC (|F(iw)|^2 |H_n(w)|^2) dw along each direction
    V[:, j] (1 per unit step, shape (n_bm, k)); out has shape (n_panels, n_bm, k).

    Only BM row n of the scaled system A p = rhs depends on C, through Z_n = Z0_n +
    C_n g~_n, as d(row n)/dC_n . p = a sigma g~_n (p_{n-1} - 2 p_n + p_{n+1}); so
    A dp = -(V_n a sigma g~_n (Delta p)_n)_n, one more substitution with the same
    factors. From h_n = p_n / (sigma Z_n): dh_n = (dp_n / sigma - h_n g~_n V_n) / Z_n,
    and d|h_n|^2 = 2 Re(conj(h_n) dh_n). Panels and variable as in ``panel_sums``.
    """
    N, J = args.K.size + 1, rule.shape[1]
    a_bm, sig = args.mech[0], args.mech[1]
    for p in prange(a.size):
        ws = _workspace(N, J)
        w, s = np.empty(J), np.empty(J)
        g = np.empty((N - 1, J), np.complex128)
        dp = np.empty((N, J), np.complex128)
        _panel_nodes(a[p], b[p], inv, rule, noise, w, s)
        _solve_at(w, args, ws)
        lower, diag, upper, rhs, du2, piv, z, _ = ws
        for n in range(N - 1):
            for i in range(J):
                g[n, i] = g_point(w[i], n, args.c, args.r, args.scale, args.dscale)
        for d in range(V.shape[1]):
            for i in range(J):
                dp[0, i] = 0.0
            for n in range(1, N):
                for i in range(J):
                    right = rhs[n + 1, i] if n < N - 1 else 0.0
                    dp[n, i] = -V[n - 1, d] * a_bm * sig * g[n - 1, i] * (
                        rhs[n - 1, i] - 2.0 * rhs[n, i] + right)
            _substitute(lower, diag, upper, du2, piv, dp)
            for n in range(N - 1):
                acc = 0.0
                for i in range(J):
                    iz = _inv(z[n, i])
                    hn = rhs[n + 1, i] * iz / sig
                    dh = (dp[n + 1, i] / sig - hn * g[n, i] * V[n, d]) * iz
                    acc += 2.0 * rule[1, i] * s[i] * (hn.real * dh.real + hn.imag * dh.imag)
                out[p, n, d] = acc


@jit
def _log_det(w, args, ws, log_scale, cur):
    """log det of the J systems at complex w (J,) as (real log of scale factors, complex
    remainder) into log_scale, cur: three-term recurrence theta_k = d_k theta_{k-1} -
    l_{k-1} u_{k-1} theta_{k-2}, renormalised by |theta_k| at every row (no pivots, no
    overflow); cur[j] = 0 if theta hits 0 exactly."""
    lower, diag, upper, rhs, _, _, z, _ = ws
    _assemble(w, args, lower, diag, upper, rhs, z)
    J = w.size
    prev = np.ones(J, np.complex128)
    for j in range(J):
        cur[j] = diag[0, j]
        log_scale[j] = 0.0
    for n in range(1, diag.shape[0]):
        for j in range(J):
            nxt = diag[n, j] * cur[j] - lower[n - 1, j] * upper[n - 1, j] * prev[j]
            a = abs(nxt)
            if a == 0.0:
                prev[j], cur[j] = 0.0, 0.0
            else:
                prev[j], cur[j] = cur[j] / a, nxt / a
                log_scale[j] += np.log(a)


@jit_parallel
def newton_roots(w0, step_cap, known, args, tol, max_iter, out, converged):
    """Newton on f = det of the scaled frequency-domain system from each complex w0[i]:
    step = -f / f' with f'/f a forward difference over eps = 1e-7 |w|, evaluated as
    the ratio f(w + eps) / f(w) from log det (valid also within eps of the root; the
    O(eps) error of f' slows convergence negligibly and does not move the root).
    Steps are capped at step_cap[i] (rad/s) so that each start stays with its nearest
    root. Roots in ``known`` (and their mirrors -conj(w)) are deflated: Newton then
    runs on f / prod (w - w_k), whose roots are the ones not yet known."""
    N = args.K.size + 1
    for i in prange(w0.size):
        work = _workspace(N, 2)
        ws, ls, ts = np.empty(2, np.complex128), np.empty(2), np.empty(2, np.complex128)
        w = w0[i]
        converged[i] = False
        for _ in range(max_iter):
            eps = 1e-7 * abs(w)
            ws[0], ws[1] = w, w + eps
            _log_det(ws, args, work, ls, ts)
            s0, t0 = ls[0], ts[0]
            if t0 == 0:
                converged[i] = True
                break
            dlog = (np.exp(ls[1] - s0) * (ts[1] / t0) - 1.0) / eps
            for k in range(known.size):
                dlog -= 1.0 / (w - known[k]) + 1.0 / (w + np.conj(known[k]))
            if dlog == 0:
                break
            step = -1.0 / dlog
            a = abs(step)
            if a > step_cap[i]:
                step *= step_cap[i] / a
            w += step
            if a <= tol * abs(w):
                converged[i] = True
                break
        out[i] = w
