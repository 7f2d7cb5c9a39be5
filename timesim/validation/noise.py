"""Checks 1 and 5 of :mod:`timesim.validation.suite` (one noise run serves both): the
mean-square profile vs the frequency integral and Welch PSDs vs the exact
expectation of the estimator (method and tolerances: :mod:`timesim.validation.suite`,
docs/validation.md)."""
from __future__ import annotations

import math
import time

import numpy as np

from timesim.constants import TWO_PI
from timesim.validation.common import N_SIGMA, Check, check_rng, skipped_check, worst_point_check

def _hann_dtft(nu, L):
    """W(nu) = sum_{t<L} w_t exp(-2 pi i nu t / L), periodic Hann w_t = sin^2(pi t / L)."""
    nu = np.asarray(nu, float)

    def D(v):
        return np.exp(-1j * np.pi * v * (L - 1) / L) * (L * np.sinc(v) / np.sinc(v / L))

    return 0.5 * D(nu) - 0.25 * D(nu - 1) - 0.25 * D(nu + 1)


def _hann_z(z, L):
    """sum_{t<L} w_t z^t for complex z with |z| <= 1, z != 1 (periodic Hann)."""
    c = np.exp(2j * np.pi / L)
    zl = z ** L

    def G(y):
        return (1 - zl) / (1 - y)     # (z c^{+-1})^L = z^L

    return 0.5 * G(z) - 0.25 * G(z * c) - 0.25 * G(z / c)


def _hann_tail(L):
    """(nu, tail, env) on a grid of nu (bins) in [0, L/2]: tail(nu0) = int_{nu0}^{L/2}
    |W|^2 dnu and env(nu0) = max_{|nu| >= nu0} |W(nu)|^2 (within the period)."""
    nu = np.linspace(0.0, L / 2, int(16 * L / 2) + 1)
    W2 = np.abs(_hann_dtft(nu, L)) ** 2
    seg = 0.5 * (W2[1:] + W2[:-1]) * np.diff(nu)
    tail = np.concatenate([np.cumsum(seg[::-1])[::-1], [0.0]])
    env = np.maximum.accumulate(W2[::-1])[::-1]
    return nu, tail, env


_GL_X, _GL_W = np.polynomial.legendre.leggauss(8)


def _panel_nodes(edges):
    a, b = edges[:-1], edges[1:]
    mid, half = 0.5 * (a + b), 0.5 * (b - a)
    f = (mid[:, None] + half[:, None] * _GL_X[None, :]).ravel()
    wts = (half[:, None] * _GL_W[None, :]).ravel()
    return f, wts


def _psd_grid(model, spectrum, dt, idx, f_top, T_seg, lam):
    """Nodes f (Hz), weights, S_c(f) (two-sided, per point in idx) on [0, f_top] for two
    panel sets (the second bisects the first), resolving the kernel and every peak."""
    from timesim.solvers.freqdomain import transfer_function
    from timesim.timedomain.stepper import discrete_rate, warped_frequency

    edges = [np.arange(0.0, f_top + 1e-9 / T_seg, 0.25 / T_seg)]
    ld = np.asarray(discrete_rate(lam[lam.imag > 0], dt))
    for l in ld:
        fp, wp = l.imag / TWO_PI, max(-l.real, 1e-9) / TWO_PI
        if fp > f_top + 4 / T_seg:
            continue
        R = 2.0 / T_seg
        u = np.linspace(-np.arcsinh(R / wp), np.arcsinh(R / wp), 33)
        edges.append(fp + wp * np.sinh(u))
    e = np.unique(np.clip(np.concatenate(edges), 0.0, f_top))
    e = e[np.concatenate([[True], np.diff(e) > 1e-12 * f_top])]
    out = []
    for ed in (e, np.sort(np.concatenate([e, 0.5 * (e[1:] + e[:-1])]))):
        f, wts = _panel_nodes(ed)
        S = np.empty((f.size, len(idx)))
        for s in range(0, f.size, 8192):
            om = TWO_PI * f[s:s + 8192]
            wa = warped_frequency(om, dt)
            Hn = transfer_function(model, wa).h[:, idx]
            S[s:s + 8192] = (spectrum.density(wa) / np.cos(0.5 * om * dt) ** 2)[:, None] \
                * np.abs(Hn) ** 2
        out.append((f, wts, S))
    return out


def _s_max_above(model, spectrum, dt, idx, lam, f_lo):
    """Largest S_c (two-sided) above f_lo (Hz) up to Nyquist, per point: on the warped
    peak centres there and a log grid (bounds what lies beyond the frequency grid)."""
    from timesim.solvers.freqdomain import transfer_function
    from timesim.timedomain.stepper import discrete_rate, warped_frequency

    ld = np.asarray(discrete_rate(lam[lam.imag > 0], dt))
    w_lo, w_hi = TWO_PI * f_lo, 0.999 * np.pi / dt
    om = np.concatenate([ld.imag, np.geomspace(w_lo, w_hi, 2000)])
    om = om[(om >= w_lo) & (om <= w_hi)]
    wa = warped_frequency(om, dt)
    S = (spectrum.density(wa) / np.cos(0.5 * om * dt) ** 2)[:, None] \
        * np.abs(transfer_function(model, wa).h[:, idx]) ** 2
    return S.max(axis=0)


def _G_sum(q, K):
    """sum_{m=0}^{K-2} (K-1-m) q^m, elementwise (closed form; direct sum near q = 1)."""
    n = K - 1
    out = np.empty_like(q)
    near = np.abs(1 - q) * n < 1e-2
    qf = q[~near]
    out[~near] = (n - (n + 1) * qf + qf ** (n + 1)) / (1 - qf) ** 2
    if near.any():
        m = np.arange(n)
        out[near] = ((n - m)[None, :] * q[near][:, None] ** m[None, :]).sum(axis=1)
    return out


def _psd_expectation(model, spectrum, chain, idx, bands, L, K, M, lam, *, B_bins=32):
    """Per point j in idx and band: (E, Var, err) of the band-averaged Welch estimate
    (one-sided density, m^2/Hz) over K segments of L steps and M members.

    E: the window's kernel |W|^2 integrated against S_c on the nodes within ``B_bins``
    of the band (both the direct and the negative-frequency image term); err: the
    change from the bisected panels plus a bound on the kernel mass outside, times the
    largest S_c. Var: segment-to-segment covariances, |E X_s(a) X_s'(b)^*|^2, for
    s = s' from the same nodes, for s != s' from the chain's modal expansion (exact
    closed form for non-overlapping segments)."""
    dt = chain.dt
    fs, T_seg = 1.0 / dt, L * dt
    U = 0.375 * L                         # sum of w_t^2 for the periodic Hann
    norm = 2.0 / (fs * U)
    top_bin = max(int(b[-1]) for bl in bands for b in bl)
    f_top = (top_bin + B_bins + 1) / T_seg
    grids = _psd_grid(model, spectrum, dt, idx, f_top, T_seg, lam)
    nu_t, tail_t, env_t = _hann_tail(L)
    s_above = _s_max_above(model, spectrum, dt, idx, lam, f_top)
    mu = chain.eig[0]
    muL = mu ** L
    a_all = chain.modal_weights(idx)
    q = np.outer(muL, muL.conj())
    Gm = _G_sum(q, K) if K > 1 else np.zeros_like(q)
    res = []
    for j, bl in enumerate(bands):
        A2 = np.outer(a_all[j], a_all[j].conj()) * Gm
        out = []
        for bins in bl:
            bins = np.asarray(bins)
            lo_b, hi_b = bins.min() - B_bins, bins.max() + B_bins
            vals = []
            for f, wts, S in grids:
                nu = f * T_seg
                C0 = np.zeros((bins.size, bins.size), complex)
                near = (nu >= lo_b) & (nu <= hi_b)
                if near.any():
                    Wm = _hann_dtft(bins[None, :] - nu[near, None], L)
                    C0 += (Wm * (wts[near] * S[near, j])[:, None]).T @ Wm.conj()
                img = nu <= B_bins - bins.min()
                if img.any():
                    Wp = _hann_dtft(bins[None, :] + nu[img, None], L)
                    C0 += (Wp * (wts[img] * S[img, j])[:, None]).T @ Wp.conj()
                vals.append(C0)
            C0 = vals[1]
            E = norm * np.real(np.trace(C0)) / bins.size
            err_int = norm * abs(np.real(np.trace(vals[1] - vals[0]))) / bins.size
            # left out: grid nodes farther than B_bins (bounded by the kernel's envelope
            # at their distance) and everything above the grid (largest S there)
            f, wts, S = grids[1]
            nu = f * T_seg
            d_dir = np.where(near, np.inf, np.maximum(bins.min() - nu, nu - bins.max()))
            d_img = np.where(img, np.inf, nu + bins.min())
            far = wts * S[:, j] * (np.interp(d_dir, nu_t, env_t, right=0.0)
                                   + np.interp(d_img, nu_t, env_t, right=0.0))
            above = s_above[j] / T_seg * 2 * np.interp(f_top * T_seg - bins.max(), nu_t, tail_t)
            tail = norm * (far.sum() + above)
            z = mu[:, None] * np.exp(2j * np.pi * bins[None, :] / L)
            What = _hann_z(z, L)                              # (n, g)
            Bm = What @ What.conj().T                         # (n, n)
            cross = 2.0 * np.real(np.sum(A2 * Bm ** 2))
            var1 = norm ** 2 / (K * bins.size) ** 2 * (K * np.sum(np.abs(C0) ** 2) + cross)
            out.append((E, var1 / M, err_int + tail))
        res.append(out)
    return res


def _bands(model, idx, T_seg, L, n_bands):
    """Per position: log-spaced bands over [0.3, 1.2] w_res/2pi (at most 16 bins each,
    bins >= 4 so that the negative-frequency overlap of the window is negligible)."""
    out = []
    for i in idx:
        f0 = model.w_res[i] / TWO_PI
        lo = max(0.3 * f0, 4.0 / T_seg)
        edges = np.geomspace(lo, max(1.2 * f0, lo * 1.5), n_bands + 1)
        bl = []
        for a, b in zip(edges[:-1], edges[1:]):
            bins = np.arange(math.ceil(a * T_seg), math.floor(b * T_seg) + 1)
            bins = bins[(bins >= 4) & (bins < L // 2)]
            if bins.size == 0:
                continue
            if bins.size > 16:
                c = bins.size // 2
                bins = bins[c - 8:c + 8]
            bl.append(bins)
        out.append(bl)
    return out


def noise_checks(label, model, co, chain, spectrum, filt, seed, key, quick, budget,
                  progress):
    """Checks 1 and 5 for one noise ``spectrum`` (``filt``: its shaping filter, None for
    white): [mean-square check, one PSD check per position]; ``key`` separates the
    random streams of the runs."""
    from scipy.signal import welch
    from scipy.stats import chi2, norm as normal

    from timesim.solvers.freqdomain import mean_square_height
    from timesim.timedomain.stepper import init_state, member_generators, run_segment, white_noise

    if filt is not None:
        from timesim.timedomain.inputs import shape_noise
    dt = co.dt
    N = model.N
    M = budget["members"]
    t0 = time.perf_counter()
    tau = chain.tau_int()
    progress(f"{label}: stationary covariance and modal statistics "
             f"({time.perf_counter() - t0:.1f} s)")
    # Welch segments of ~0.05 s (20 Hz bins); chunks of whole segments, <= 64 MB of trace
    T_seg = 0.05
    L = int(round(T_seg / dt))
    L += L % 2
    T_seg = L * dt
    per_chunk_mem = L * (N - 1) * M * 8
    chunk = L * max(1, int(64e6 // per_chunk_mem))
    n_chunks = max(4, int(budget["noise"] / (N * M * chunk)))
    batch_chunks = max(1, math.ceil(20 * tau.max() / (chunk * dt)))
    long_batches = (n_chunks // batch_chunks) * M >= 16
    if not long_batches:
        batch_chunks = 1
    n_batches = n_chunks // batch_chunks
    n_chunks = n_batches * batch_chunks
    x = model.x
    L_m = model.params.L
    idx = np.unique([int(np.argmin(np.abs(x - f * L_m))) for f in (0.2, 0.5, 0.8)])
    gens = member_generators(seed + key, M)
    X0, xf = chain.draw(check_rng(seed + key, 10_000), M)
    st = init_state(co, n_members=M, X0=X0)
    sigma = spectrum.sigma
    bsum = np.zeros((n_batches, N - 1, M))
    psd = 0.0
    acc = np.zeros((N - 1, M))
    t_run = time.perf_counter()
    for c in range(n_chunks):
        W = white_noise(gens, chunk, sigma, dt)
        if filt is not None:
            W, xf = shape_noise(filt, xf, W)
        st, out = run_segment(co, st, noise=W, record_every=1)
        tr = out.trace
        acc += np.einsum("tnm,tnm->nm", tr, tr)
        if (c + 1) % batch_chunks == 0:
            bsum[(c + 1) // batch_chunks - 1] = acc / (batch_chunks * chunk)
            acc[:] = 0.0
        _, p = welch(tr[:, idx, :], fs=1.0 / dt, window="hann", nperseg=L, noverlap=0,
                     detrend=False, scaling="density", axis=0)
        psd = psd + p
    if not out.finite:
        raise RuntimeError(f"validate: the {label} run produced non-finite values")
    wall = time.perf_counter() - t_run
    T_run = n_chunks * chunk * dt
    progress(f"{label}: {M} members x {T_run:.3g} s stepped in {wall:.1f} s")
    b = bsum.reshape(n_batches, N - 1, M)
    mean = b.mean(axis=(0, 2))
    nb = n_batches * M
    se = b.std(axis=(0, 2), ddof=1) / math.sqrt(nb)
    R0 = chain.variance()
    se_model = np.sqrt(2 * R0 ** 2 * tau / (T_run * M))
    n_eff = T_run * M / tau
    ms = mean_square_height(model, spectrum, tol=1e-4 if quick else 1e-5)
    if long_batches:
        # the batch-means estimate is itself noisy (relative sd 1/sqrt(2 n_b)) and biased
        # low by autocorrelation tails longer than a batch: never go below the exact one
        se_used = np.maximum(se, se_model)
        how = (f"stderr = max(batch means, exact from n_eff); {nb} batch means of "
               f"{batch_chunks * chunk * dt:.3g} s ({n_batches} per member x {M} members, "
               f">= 20 tau_int = {20 * tau.max():.3g} s)")
    else:
        se_used = se_model
        how = (f"batches would be shorter than 20 tau_int = {20 * tau.max():.3g} s within "
               f"the budget: stderr from the exact effective sample count n_eff")
    tol = N_SIGMA * se_used + ms.rel_error * ms.value
    chk1 = worst_point_check(
        f"mean square <h^2>(x), {label}", mean, ms.value, tol, "m^2",
        f"start: exact stationary draw of the chain (no burn-in); {M} members x "
        f"{T_run:.3g} s; {how}; min n_eff = {n_eff.min():.3g}; batch/model stderr ratio "
        f"{np.median(se / se_model):.2f} (median); max |rel dev| "
        f"{np.abs(mean / ms.value - 1).max():.3g}; quadrature rel. error <= "
        f"{ms.rel_error.max():.1e}", x,
        stderr=se_used, stderr_batch=se, stderr_model=se_model, n_eff=n_eff, chain_value=R0)
    # ---- PSD
    K = n_chunks * (chunk // L)
    psd = psd / n_chunks                                     # mean over segments, per member
    bands = _bands(model, idx, T_seg, L, 8 if quick else 12)
    from timesim.solvers.statespace import jacobian
    lam = np.linalg.eigvals(jacobian(model)[0])
    t1 = time.perf_counter()
    expect = _psd_expectation(model, spectrum, chain, idx, bands, L, K, M, lam)
    progress(f"{label}: Welch expectation and degrees of freedom ({time.perf_counter() - t1:.1f} s)")
    n_tests = sum(len(bl) for bl in bands)
    p_fam = 2 * normal.sf(N_SIGMA)
    p = p_fam / max(n_tests, 1)
    checks = [chk1]
    n_drop = 0
    for j, i in enumerate(idx):
        rows = []
        for bins, (E, var, err) in zip(bands[j], expect[j]):
            if not err <= 0.01 * E:       # deterministic error not small against E
                n_drop += 1
                continue
            est = float(psd[bins, j, :].mean())
            nu = 2 * E ** 2 / var
            lo = chi2.ppf(p / 2, nu) / nu
            hi = chi2.isf(p / 2, nu) / nu
            r = est / E
            rel = err / E
            rows.append((bins, r, lo - rel, hi + rel, nu, E, est))
        if not rows:
            checks.append(skipped_check(f"PSD at x = {x[i] * 1e3:.3g} mm, {label}",
                                "no band with a grid/tail error below 1% of the expectation"))
            continue
        score = [max((r - 1) / (hi - 1), (1 - r) / (1 - lo)) for _, r, lo, hi, *_ in rows]
        k = int(np.argmax(score))
        bins, r, lo, hi, nu, E, est = rows[k]
        passed = all(lo_ <= r_ <= hi_ for _, r_, lo_, hi_, *_ in rows)
        nus = [row[4] for row in rows]
        fb = [row[0] / T_seg for row in rows]
        checks.append(Check(
            f"PSD at x = {x[i] * 1e3:.3g} mm, {label}", r, 1.0,
            (hi - 1) if r >= 1 else (1 - lo), passed,
            f"Welch/expectation in {len(rows)} bands {fb[0][0]:.4g}..{fb[-1][-1]:.4g} Hz "
            f"(bins of {1 / T_seg:.3g} Hz, {K} segments x {M} members); worst band at "
            f"{bins.mean() / T_seg:.4g} Hz, interval [{lo:.3f}, {hi:.3f}], nu = {nu:.3g} "
            f"(range {min(nus):.3g}..{max(nus):.3g}); level {p_fam:.1e} family-wise over "
            f"{n_tests} bands ({n_drop} dropped: grid/tail error > 1% of E)", "1",
            details={"band_hz": [float(bb.mean() / T_seg) for bb, *_ in rows],
                     "ratio": [row[1] for row in rows], "lo": [row[2] for row in rows],
                     "hi": [row[3] for row in rows], "nu": nus,
                     "expected_m2_per_hz": [row[5] for row in rows]}))
    return checks
