"""Time-domain speed: the O(N) implicit-midpoint stepper against explicit baselines.

For N = 1000 and 4000 at the default dt (timesim.timedomain.stepper.DEFAULT_DT = 10 us)
this reports

* ns per segment-step (one point advanced one step; per member), for M = 1 and
  the M with the lowest figure, and wall seconds per simulated second per
  realisation (stepping plus the noise draw, which runs outside the kernel);
* one core: ``threads = 1`` (process CPU time, the best M);
* threads: per-realisation wall s per simulated s for M = 1, 2, 4 with 1 and 2
  numba threads (``run_segment(threads=...)``: members spread over the threads),
  each case timed in alternation with the others (best of ``--repeat`` rounds of
  wall time), with the 2-thread / 1-thread ratio from the same rounds and the
  load average before and after; the same with online adaptation ([adaptation]
  defaults: C updated, and the midpoint system re-factored, every K = 10 steps); and,
  for comparison, two independent single-threaded processes (spawned) running
  the best-M job at once;
* recording: the loop with 10 traces recorded every step (selected inside the
  kernel) against recording all N - 1 points every step, M = 1, same rounds;
* baselines, on the same linear right-hand side dX/dt = J X + b P evaluated in
  O(N) by a numba kernel (tridiagonal pressure solve + local blocks; checked
  against the dense J at N = 30): scipy ``solve_ivp`` RK45 (rtol 1e-3, atol
  1e-6 in the rescaled state of timesim.solvers.statespace.state_scaling) on a short free
  response, and a numba RK4 (noise held constant over each step) at equal
  accuracy, i.e. the largest dt at which RK4's stationary <h_n^2> is within
  0.5% of the exact continuous value at every BM point (the stepper's error is
  0 at any dt: the Cayley map with step-integral noise has exactly the
  continuous stationary covariance). That dt comes from the exact discrete
  Lyapunov equation of the RK4 chain at ``--rk-N`` points (the fastest modes and
  kernel rates, which set it, do not depend on N), and is capped by RK4's
  stability limit 2.785 / max |lambda|;
* memory: the bytes of every array the stepper holds (coefficients, state,
  the kernel's scratch: per thread one member's copy and rows, or for lockstep
  (M >= LOCKSTEP_MIN_MEMBERS) the record array of all blocks), O(N M), and the peak of Python-side
  allocations of one ``run_segment`` call (tracemalloc).

Timings are the best of ``--repeat`` runs of process CPU time for single-core
figures (less inflated by other load on shared cores) and wall time for the
two-process figure; the load average is printed. Default model: zero-derivative
kernel, alpha1 = 5, alpha2 = 10 (stiff: max |lambda| ~ 1.3e6 1/s), C_99 (near
criticality, stable).

    python benchmarks/timedomain_speed.py [--N 1000,4000] [--members 1,2,4,8,16]

Measured results: docs/benchmarks.md (Time-domain stepper).
"""
from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import os
import time
import tracemalloc

import numba
import numpy as np
import scipy.linalg as sla
from numba import njit

from timesim.config.loader import load_config
from timesim.model import design
from timesim.solvers.statespace import (jacobian, layout, pressure_matrix, segment_blocks,
                                        state_scaling)
from timesim.timedomain.stepper import (DEFAULT_DT, design_stepper, from_statespace, init_state,
                             member_generators, run_segment, to_statespace, white_noise)

SIGMA = 1e-3   # Pa s^1/2
VAR_TOL = 5e-3  # the accuracy spec: stationary <h^2> within 0.5%


def make_model(N, kernel, f):
    """Box model with N points, ``kernel`` (a [kernel] TOML body) and C_100f."""
    return design(load_config(text=f"[model]\nN = {N}\n[kernel]\n{kernel}\n"
                                   f'[activity]\ntype = "cancel"\nf = {f}\n'))


def best_of(fn, repeat, clock=time.process_time):
    """Best time (s, by ``clock``) of ``fn()`` over ``repeat`` calls, after a warm-up call."""
    fn()
    best = math.inf
    for _ in range(repeat):
        t = clock()
        fn()
        best = min(best, clock() - t)
    return best


# --------------------------------------------------------------------------- O(N) rhs

class Rhs:
    """dX/dt = D X + B p + b0 P with M p = E D X + E b0 P, on the stepper's (N, s, M)
    layout: per point a dense local block D_n (C included), tridiagonal M."""

    def __init__(self, model):
        lay = layout(model)
        N, s = model.N, lay.per_segment
        D0, D1, ow = segment_blocks(model)
        D = np.zeros((N, s, s))
        D[0, :2, :2] = ow
        D[1:] = D0 + model.C[:, None, None] * D1
        p = model.params
        self.sig_inv = np.concatenate([[1 / p.sigma_ow], np.full(N - 1, 1 / p.sigma_bm)])
        self.inj = np.zeros(N)
        self.inj[0] = p.G_me
        ab = pressure_matrix(model)
        self.upper = np.zeros(N)
        self.lower = np.zeros(N)
        self.upper[:-1] = ab[0, 1:]
        self.lower[1:] = ab[2, :-1]
        self.main = ab[1].copy()
        self.D = D
        self.N, self.s = N, s

    def args(self):
        """The arrays of :func:`_rhs` and :func:`_rk4` after the state arguments."""
        return (self.D, self.sig_inv, self.inj, self.lower, self.main, self.upper)


@njit(cache=True)
def _rhs(X, P, D, sig_inv, inj, lower, main, upper, out, cp, dp):
    """out <- dX/dt for X (N, s, M) and input pressure P (M,)."""
    N, s, M = X.shape
    for n in range(N):
        for m in range(M):
            for i in range(s):
                acc = 0.0
                for j in range(s):
                    acc += D[n, i, j] * X[n, j, m]
                out[n, i, m] = acc
    for m in range(M):        # Thomas: M p = (D X)_v + b0 P (velocity rows)
        r = out[0, 0, m] + inj[0] * sig_inv[0] * P[m]
        c = upper[0] / main[0]
        cp[0, m] = c
        dp[0, m] = r / main[0]
        for n in range(1, N):
            den = main[n] - lower[n] * cp[n - 1, m]
            cp[n, m] = upper[n] / den
            r = out[n, 0, m] + inj[n] * sig_inv[n] * P[m]
            dp[n, m] = (r - lower[n] * dp[n - 1, m]) / den
        for n in range(N - 2, -1, -1):
            dp[n, m] -= cp[n, m] * dp[n + 1, m]
        for n in range(N):
            out[n, 0, m] += sig_inv[n] * (dp[n, m] + inj[n] * P[m])


@njit(cache=True)
def _rk4(X, U, dt, D, sig_inv, inj, lower, main, upper):
    """Classical RK4 over U.shape[0] steps; input pressure U[k] (M,) held over step k."""
    N, s, M = X.shape
    k1 = np.empty_like(X)
    k2 = np.empty_like(X)
    k3 = np.empty_like(X)
    k4 = np.empty_like(X)
    Y = np.empty_like(X)
    cp = np.empty((N, M))
    dp = np.empty((N, M))
    for k in range(U.shape[0]):
        P = U[k]
        _rhs(X, P, D, sig_inv, inj, lower, main, upper, k1, cp, dp)
        for n in range(N):
            for i in range(s):
                for m in range(M):
                    Y[n, i, m] = X[n, i, m] + 0.5 * dt * k1[n, i, m]
        _rhs(Y, P, D, sig_inv, inj, lower, main, upper, k2, cp, dp)
        for n in range(N):
            for i in range(s):
                for m in range(M):
                    Y[n, i, m] = X[n, i, m] + 0.5 * dt * k2[n, i, m]
        _rhs(Y, P, D, sig_inv, inj, lower, main, upper, k3, cp, dp)
        for n in range(N):
            for i in range(s):
                for m in range(M):
                    Y[n, i, m] = X[n, i, m] + dt * k3[n, i, m]
        _rhs(Y, P, D, sig_inv, inj, lower, main, upper, k4, cp, dp)
        for n in range(N):
            for i in range(s):
                for m in range(M):
                    X[n, i, m] += dt / 6.0 * (k1[n, i, m] + 2 * k2[n, i, m] + 2 * k3[n, i, m]
                                              + k4[n, i, m])


def check_rhs(kernel, f):
    """The O(N) rhs equals J X + b P from the dense statespace.jacobian (N = 30)."""
    m = make_model(30, kernel, f)
    co = design_stepper(m, DEFAULT_DT)
    J, b, _ = jacobian(m)
    T = state_scaling(m)
    x = T * np.random.default_rng(0).standard_normal(T.size)
    rhs = Rhs(m)
    X = from_statespace(co, x[:, None])
    out = np.empty_like(X)
    _rhs(X, np.array([0.7]), *rhs.args(), out, np.empty((m.N, 1)), np.empty((m.N, 1)))
    got = to_statespace(co, out)[:, 0]
    ref = J @ x + b * 0.7
    err = np.max(np.abs((got - ref) / T)) / np.max(np.abs(ref / T))
    assert err < 1e-10, err
    return err


# --------------------------------------------------------------------------- RK4 accuracy

def rk4_equal_accuracy_dt(model):
    """Largest dt with max_n |<h_n^2>_RK4 / <h_n^2> - 1| <= VAR_TOL (exact discrete
    Lyapunov of the RK4 chain with the noise held over each step), and RK4's stability
    limit; also the stepper's error at DEFAULT_DT by the same route."""
    J, b, _ = jacobian(model)
    T = state_scaling(model)
    Js, bs = J * (T[None, :] / T[:, None]), b / T
    h = layout(model).h
    Pc = sla.solve_continuous_lyapunov(Js, -SIGMA ** 2 * np.outer(bs, bs))
    ref = np.diag(Pc)[h]
    lam = np.linalg.eigvals(Js)
    dt_stab = 2.785 / np.abs(lam).max()
    eye = np.eye(Js.shape[0])

    def err_rk4(dt):
        Z = dt * Js
        Z2 = Z @ Z
        Z3 = Z2 @ Z
        z = dt * lam                  # eigenvalues of R are the RK4 polynomial of dt lambda
        if np.abs(1 + z + z ** 2 / 2 + z ** 3 / 6 + z ** 4 / 24).max() >= 1:
            return math.inf
        R = eye + Z + Z2 / 2 + Z3 / 6 + Z3 @ Z / 24
        G = eye + Z / 2 + Z2 / 6 + Z3 / 24
        g = G @ bs
        Pd = sla.solve_discrete_lyapunov(R, SIGMA ** 2 * dt * np.outer(g, g))
        return float(np.abs(np.diag(Pd)[h] / ref - 1).max())

    def err_cayley(dt):
        hh = dt / 2
        A = np.linalg.solve(eye - hh * Js, eye + hh * Js)
        g = np.linalg.solve(eye - hh * Js, bs)
        Pd = sla.solve_discrete_lyapunov(A, SIGMA ** 2 * dt * np.outer(g, g))
        return float(np.abs(np.diag(Pd)[h] / ref - 1).max())

    lo, hi = 1e-8, dt_stab * 0.999
    if err_rk4(hi) <= VAR_TOL:
        dt_acc = hi
    else:
        for _ in range(10):          # bisection in log dt to < 1%
            mid = math.sqrt(lo * hi)
            lo, hi = (mid, hi) if err_rk4(mid) <= VAR_TOL else (lo, mid)
        dt_acc = lo
    return dict(dt_rk4=dt_acc, rk4_err=err_rk4(dt_acc), dt_rk4_stability=dt_stab,
                stepper_err_default_dt=err_cayley(DEFAULT_DT))


# --------------------------------------------------------------------------- stepper timing

def time_stepper(model, M, steps, repeat, dt=DEFAULT_DT):
    """One core (threads = 1), M members: ns per segment-step and wall s per simulated s
    (best process CPU time of ``repeat`` runs of ``steps`` steps)."""
    co = design_stepper(model, dt)
    gens = member_generators(0, M)
    W = white_noise(gens, steps, SIGMA, dt)
    st = init_state(co, n_members=M)
    st, _ = run_segment(co, st, noise=W, threads=1)   # compile, leave the zero state
    t_run = best_of(lambda: run_segment(co, st, noise=W, threads=1), repeat)
    t_noise = best_of(lambda: white_noise(gens, steps, SIGMA, dt), repeat)
    N = model.N
    return dict(M=M, ns_per_seg_step=t_run / steps / N / M * 1e9,
                ns_per_seg_step_lockstep=t_run / steps / N * 1e9,
                noise_ns_per_step_member=t_noise / steps / M * 1e9,
                wall_s_per_sim_s=(t_run + t_noise) / M / (steps * dt))


def alternating_rounds(cases: dict, repeat: int, cpu: dict | None = None) -> dict:
    """Wall time of each case (a no-argument callable), best over ``repeat`` rounds in
    which every case runs once in turn (so slow phases of the shared machine hit all
    cases alike); returns {name: best wall s}. ``cpu``: filled with the best process
    CPU time of each case (all threads summed: threads that spin would show here)."""
    for fn in cases.values():
        fn()                                          # compile / warm up
    best = {k: math.inf for k in cases}
    best_cpu = {k: math.inf for k in cases}
    for _ in range(repeat):
        for k, fn in cases.items():
            t, c = time.perf_counter(), time.process_time()
            fn()
            best[k] = min(best[k], time.perf_counter() - t)
            best_cpu[k] = min(best_cpu[k], time.process_time() - c)
    if cpu is not None:
        cpu.update(best_cpu)
    return best


def time_threads(model, members, steps, repeat, dt=DEFAULT_DT, adapt=False):
    """Per-realisation wall s per simulated s, (M, threads) for M in ``members`` and
    threads 1 and 2 (noise draw included); optional online adaptation (held at the
    target so that C keeps moving but stays bounded: m starts at h0^2)."""
    from timesim.config.specs import AdaptationSpec
    from timesim.timedomain.adaptation import design_adaptation

    co = design_stepper(model, dt)
    ad = design_adaptation(model, AdaptationSpec(enabled=True), h0=np.full(model.x.size, 1e-8),
                           C_100=model.C / 0.99) \
        if adapt else None
    cases = {}
    for M in members:
        gens = member_generators(0, M)
        W = white_noise(gens, steps, SIGMA, dt)
        st = init_state(co, n_members=M)
        kc = None
        if ad is not None:
            st = st._replace(msq=ad.initial_msq(M))
            kc = ad.coeffs(dt)
        for threads in (1, 2):
            def job(st=st, W=W, gens=gens, kc=kc, threads=threads):
                white_noise(gens, steps, SIGMA, dt)
                run_segment(co, st, noise=W, adapt=kc, threads=threads)
            cases[(M, threads)] = job
    load0 = os.getloadavg()[0]
    cpu = {}
    best = alternating_rounds(cases, repeat, cpu)
    load1 = os.getloadavg()[0]
    rows = []
    for M in members:
        one, two = best[(M, 1)], best[(M, 2)]
        rows.append(dict(M=M, adaptation=adapt,
                         wall_s_per_sim_s_1_thread=one / M / (steps * dt),
                         wall_s_per_sim_s_2_threads=two / M / (steps * dt),
                         speedup_2_threads=one / two,
                         cpu_s_per_sim_s_1_thread=cpu[(M, 1)] / M / (steps * dt),
                         cpu_s_per_sim_s_2_threads=cpu[(M, 2)] / M / (steps * dt)))
    return dict(rows=rows, load_before=load0, load_after=load1)


def time_recording(model, steps, repeat, n_traces=10, dt=DEFAULT_DT):
    """M = 1, a trace row after every step: n_traces points selected in the kernel vs all
    N - 1 points, each against no recording (overheads as fractions)."""
    co = design_stepper(model, dt)
    W = white_noise(member_generators(0, 1), steps, SIGMA, dt)
    st = init_state(co)
    pts = np.unique(np.linspace(0, model.N - 2, n_traces).astype(np.int64))
    best = alternating_rounds({
        "none": lambda: run_segment(co, st, noise=W),
        "selected": lambda: run_segment(co, st, noise=W, record_every=1, trace_points=pts),
        "all": lambda: run_segment(co, st, noise=W, record_every=1)}, repeat)
    return dict(n_traces=int(pts.size), wall_s=best,
                overhead_selected=best["selected"] / best["none"] - 1,
                overhead_all=best["all"] / best["none"] - 1)


def _worker(args):
    N, kernel, f, M, steps, dt, barrier = args
    model = make_model(N, kernel, f)
    co = design_stepper(model, dt)
    gens = member_generators(1, M)
    st = init_state(co, n_members=M)
    st, _ = run_segment(co, st, noise=white_noise(gens, 50, SIGMA, dt))   # compile
    barrier.wait()
    t, c = time.perf_counter(), time.process_time()
    for _ in range(3):
        st, _ = run_segment(co, st, noise=white_noise(gens, steps, SIGMA, dt), threads=1)
    return time.perf_counter() - t, time.process_time() - c


def time_two_processes(N, kernel, f, M, steps, dt=DEFAULT_DT):
    """Two spawned single-threaded processes of M members each, started together: wall
    and CPU s per simulated s per realisation."""
    ctx = mp.get_context("spawn")      # fork after numba's thread pool started is unsafe
    with ctx.Manager() as mgr:
        barrier = mgr.Barrier(2)
        with ctx.Pool(2) as pool:
            res = pool.map(_worker, [(N, kernel, f, M, steps, dt, barrier)] * 2)
    wall = max(r[0] for r in res)
    cpu = max(r[1] for r in res)
    member_steps = 2 * M * 3 * steps
    # wall: what the two processes achieved on the (shared) machine; cpu: the same with
    # each process on a core of its own (the slower process's CPU time as the wall time)
    return dict(M=M, processes=2, wall_s=wall, cpu_s=cpu,
                ns_per_seg_step_aggregate=wall / member_steps / N * 1e9,
                wall_s_per_sim_s_per_realisation=wall / (member_steps * dt),
                ns_per_seg_step_aggregate_cpu=cpu / member_steps / N * 1e9,
                s_per_sim_s_per_realisation_cpu=cpu / (member_steps * dt))


# --------------------------------------------------------------------------- baselines

def time_rk45(model, span, M_check=False):
    """scipy RK45 on the O(N) right-hand side, a free response over ``span`` s: steps,
    rhs calls, CPU s per simulated s."""
    from scipy.integrate import solve_ivp

    co = design_stepper(model, DEFAULT_DT)
    rhs = Rhs(model)
    T = state_scaling(model)
    N, s = model.N, rhs.s
    args = rhs.args()
    X = np.zeros((N, s, 1))
    out = np.empty_like(X)
    cp, dp = np.empty((N, 1)), np.empty((N, 1))
    P0 = np.zeros(1)

    def fun(t, y):
        X[:] = from_statespace(co, (T * y)[:, None])
        _rhs(X, P0, *args, out, cp, dp)
        return to_statespace(co, out)[:, 0] / T

    y0 = np.random.default_rng(0).standard_normal(T.size)
    fun(0.0, y0)
    t = time.process_time()
    sol = solve_ivp(fun, (0.0, span), y0, method="RK45", rtol=1e-3, atol=1e-6)
    cpu = time.process_time() - t
    return dict(span_s=span, n_steps=int(sol.t.size - 1), nfev=int(sol.nfev),
                mean_dt_s=span / max(sol.t.size - 1, 1), cpu_s=cpu,
                wall_s_per_sim_s=cpu / span, status=sol.message)


def time_rk4(model, dt, steps, repeat, M=1):
    """Numba RK4 at step ``dt``: ns per segment-step and s per simulated s (noise draw
    included)."""
    rhs = Rhs(model)
    X = np.zeros((model.N, rhs.s, M))
    U = np.random.default_rng(0).standard_normal((steps, M)) * SIGMA / math.sqrt(dt)
    _rk4(X, U[:2], dt, *rhs.args())
    t = best_of(lambda: _rk4(X, U, dt, *rhs.args()), repeat)
    t_noise = best_of(lambda: np.random.default_rng(0).standard_normal((steps, M)), repeat)
    return dict(dt_s=dt, M=M, ns_per_seg_step=t / steps / model.N / M * 1e9,
                wall_s_per_sim_s=(t + t_noise) / M / (steps * dt))


# --------------------------------------------------------------------------- memory

def memory(model, M, dt=DEFAULT_DT):
    """Bytes of the stepper's arrays (coefficients, state, kernel scratch) and the
    Python-side peak of one run_segment call."""
    from timesim.timedomain.lockstep import LANES
    from timesim.timedomain.stepper import LOCKSTEP_MIN_MEMBERS

    co = design_stepper(model, dt)
    coeff_bytes = sum(a.nbytes for a in co.kernel[:-1])
    st = init_state(co, n_members=M)
    state_bytes = st.X.nbytes + st.C.nbytes + st.h2_sum.nbytes
    N, S = model.N, co.per_point
    if M >= LOCKSTEP_MIN_MEMBERS:     # record array: S + 9 fields per point and lane
        scratch = -(-M // LANES) * LANES * (N + 2) * (S + 9) * 8
    else:                             # per thread: 7 rows + one member's copy
        scratch = (7 * N + N * S + 3 * (N - 1)) * 8
    W = white_noise(member_generators(0, M), 1000, SIGMA, dt)
    run_segment(co, st, noise=W)
    tracemalloc.start()
    run_segment(co, st, noise=W)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return dict(N=model.N, M=M, coefficients_bytes=coeff_bytes, state_bytes=state_bytes,
                kernel_scratch_bytes=scratch,
                bytes_per_point_member=state_bytes / (model.N * M),
                run_segment_python_peak_bytes=peak, noise_block_bytes=W.nbytes)


# --------------------------------------------------------------------------- main

def main():
    """Parse the options, run every measurement and print (optionally write JSON)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--N", default="1000,4000")
    ap.add_argument("--members", default="1,2,4,8,16")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--kernel", default='type = "zero_derivative"\nalpha1 = 5.0\nalpha2 = 10.0')
    ap.add_argument("--f", type=float, default=0.99)
    ap.add_argument("--rk-N", type=int, default=200, dest="rk_N")
    ap.add_argument("--rk45-span", type=float, default=2e-3, dest="rk45_span")
    ap.add_argument("--thread-members", default="1,2,4", dest="thread_members",
                    help="M values of the threads table")
    ap.add_argument("--no-baselines", action="store_true", dest="no_baselines",
                    help="skip RK45, RK4 and the equal-accuracy dt (stepper figures only)")
    ap.add_argument("--json", metavar="FILE", help="also write all numbers as JSON")
    args = ap.parse_args()
    dt = DEFAULT_DT
    out = {"kernel": args.kernel, "f": args.f, "dt_s": dt, "cpu_count": os.cpu_count()}
    print(f"timedomain speed: kernel {args.kernel!r}, f = {args.f}, dt = {dt:g} s, "
          f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    print(f"numba {numba.__version__}, threading layer "
          f"{numba.config.THREADING_LAYER!r}, NUMBA_NUM_THREADS = {numba.config.NUMBA_NUM_THREADS}")
    if numba.config.NUMBA_NUM_THREADS < 2:
        print("note: NUMBA_NUM_THREADS < 2: the 2-thread cases run on one thread")
    acc = None
    if not args.no_baselines:
        out["rhs_check_rel_err"] = check_rhs(args.kernel, args.f)
        acc = rk4_equal_accuracy_dt(make_model(args.rk_N, args.kernel, args.f))
        out["accuracy"] = acc
    if acc is not None:
        print(f"equal accuracy (stationary <h^2> within {VAR_TOL:.1%} at every point, N = "
              f"{args.rk_N}): RK4 dt = {acc['dt_rk4'] * 1e6:.3g} us (error "
              f"{acc['rk4_err']:.2%}; stability limit {acc['dt_rk4_stability'] * 1e6:.3g} us); "
              f"stepper at {dt * 1e6:g} us: error {acc['stepper_err_default_dt']:.1e}")
    members = [int(v) for v in args.members.split(",")]
    thread_members = [int(v) for v in args.thread_members.split(",")]
    out["runs"] = []
    for N in (int(v) for v in args.N.split(",")):
        model = make_model(N, args.kernel, args.f)
        rows = [time_stepper(model, M, args.steps, args.repeat, dt) for M in members]
        best = min(rows, key=lambda r: r["ns_per_seg_step"])
        threads = time_threads(model, thread_members, args.steps, args.repeat, dt)
        threads_ad = time_threads(model, thread_members, args.steps, args.repeat, dt,
                                  adapt=True)
        recording = time_recording(model, args.steps, args.repeat, dt=dt) if N <= 1000 else None
        two = time_two_processes(N, args.kernel, args.f, best["M"], args.steps, dt)
        rk45 = rk4 = None
        if not args.no_baselines:
            rk45 = time_rk45(model, args.rk45_span)
            rk4 = time_rk4(model, acc["dt_rk4"], max(200, args.steps // 4), args.repeat)
        mem = [memory(model, M, dt) for M in (1, best["M"])]
        res = dict(N=N, stepper=rows, best_M=best["M"], threads=threads,
                   threads_adaptation=threads_ad, recording=recording, two_processes=two,
                   rk45=rk45, rk4=rk4, memory=mem)
        out["runs"].append(res)
        print(f"\nN = {N}")
        print(f"{'M':>3} {'ns/seg-step/member':>19} {'all M':>9} {'noise ns/step':>14} "
              f"{'wall s/sim s/realisation':>25}")
        for r in rows:
            print(f"{r['M']:3d} {r['ns_per_seg_step']:19.2f} {r['ns_per_seg_step_lockstep']:9.1f} "
                  f"{r['noise_ns_per_step_member']:14.1f} {r['wall_s_per_sim_s']:25.3f}")
        one = rows[0]
        print(f"one core : M = 1 {one['ns_per_seg_step']:.2f} ns/seg-step, "
              f"{one['wall_s_per_sim_s']:.3f} s/s; best M = {best['M']}: "
              f"{best['ns_per_seg_step']:.2f} ns/seg-step, {best['wall_s_per_sim_s']:.3f} s/s "
              "per realisation")
        for name, tab in (("threads", threads), ("threads, online adaptation", threads_ad)):
            print(f"{name} (wall, best of {args.repeat} alternating rounds, load "
                  f"{tab['load_before']:.2f} -> {tab['load_after']:.2f}): per-realisation wall "
                  "s per simulated s")
            print(f"{'M':>5} {'1 thread':>9} {'2 threads':>10} {'ratio 1/2':>10} "
                  f"{'CPU s/s, 1 thread':>18} {'2 threads':>10}")
            for r in tab["rows"]:
                print(f"{r['M']:5d} {r['wall_s_per_sim_s_1_thread']:9.3f} "
                      f"{r['wall_s_per_sim_s_2_threads']:10.3f} {r['speedup_2_threads']:10.2f} "
                      f"{r['cpu_s_per_sim_s_1_thread']:18.3f} "
                      f"{r['cpu_s_per_sim_s_2_threads']:10.3f}")
        print(f"two cores, two processes x M = {two['M']} (one thread each): "
              f"{two['wall_s_per_sim_s_per_realisation']:.3f} s/s per realisation (wall, "
              f"load {os.getloadavg()[0]:.2f}); CPU time "
              f"{two['s_per_sim_s_per_realisation_cpu']:.3f} s/s per realisation")
        if recording is not None:
            print(f"recording every step, M = 1: {recording['n_traces']} traces selected in the "
                  f"kernel {recording['overhead_selected']:+.1%}, all {N - 1} points "
                  f"{recording['overhead_all']:+.1%}, over no recording")
        if rk45 is not None:
            print(f"RK45 (solve_ivp, numba O(N) rhs, {rk45['span_s'] * 1e3:g} ms free response): "
                  f"{rk45['n_steps']} steps (mean dt {rk45['mean_dt_s'] * 1e6:.3g} us), "
                  f"{rk45['nfev']} rhs calls, {rk45['wall_s_per_sim_s']:.3g} s/s -> ratio "
                  f"{rk45['wall_s_per_sim_s'] / one['wall_s_per_sim_s']:.3g}x the stepper (M = 1)")
            print(f"RK4 at equal accuracy (dt = {rk4['dt_s'] * 1e6:.3g} us, numba, M = 1): "
                  f"{rk4['ns_per_seg_step']:.1f} ns/seg-step, {rk4['wall_s_per_sim_s']:.3g} s/s "
                  f"-> ratio {rk4['wall_s_per_sim_s'] / one['wall_s_per_sim_s']:.3g}x the "
                  "stepper (M = 1)")
        for mm in mem:
            print(f"memory M = {mm['M']}: coefficients {mm['coefficients_bytes'] / 1e6:.2f} MB, "
                  f"state {mm['state_bytes'] / 1e6:.3f} MB ({mm['bytes_per_point_member']:.0f} "
                  f"B per point and member) + kernel scratch "
                  f"{mm['kernel_scratch_bytes'] / 1e6:.3f} MB (per thread below M = 4); "
                  f"Python-side "
                  f"peak of run_segment {mm['run_segment_python_peak_bytes'] / 1e6:.3f} MB "
                  f"(includes its input block {mm['noise_block_bytes'] / 1e6:.3f} MB)")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1, default=str)


if __name__ == "__main__":
    main()
