"""Benchmark: batched fixed-step NI (``solver="rk8-switch"``) against scipy LSODA per point at
equal accuracy, sequential and batched, and the chapter-4 bifurcation diagram end to end.
Prints the ratios measured in this run.

    python benchmarks/bench_ni.py                          # 64 Ω x 2 initial states
    python benchmarks/bench_ni.py --omegas 400 --ics 3     # the chapter-4 diagram

Equal accuracy: every integrator is measured against the event-restarted DOP853 reference
(rtol 1e-12, ``tests/reference.py``) over 20 periods on the Ω = 0.95 attractor (60 switch
crossings); LSODA gets the loosest tolerance of a ladder whose error is not larger than
ours, or its most accurate one when none is (then LSODA is compared at a lower accuracy
than ours, and the ratio is a lower bound). scipy integrates a plain NumPy/`math`
right-hand side of eq 3.31a (no JAX dispatch per call). Each point integrates the same
periods (transient plus record, samples in the record) in every method. Times are wall
clock and process CPU time (the CPU ratio is the fairer one on a shared machine: XLA may
use both cores, LSODA one); compilation is reported separately.
"""

import argparse
import math
import pathlib
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
from scipy.integrate import solve_ivp

import hypoidjax as hj


sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "tests"))
from reference import scipy_reference  # noqa: E402


def numpy_rhs(pair, omega):
    """eq 3.31a for the Table 3.1 pattern (first harmonics only) as a plain Python function."""
    k = np.asarray(pair.k_d.coeffs)
    lam = np.asarray(pair.lam_pd.coeffs)
    e = np.asarray(pair.te.coeffs)
    zeta, eta, tp, tg = float(pair.zeta), float(pair.eta), float(pair.Tp), float(pair.Tg)
    assert k.shape == lam.shape == e.shape == (3,), "numpy_rhs covers first-harmonic series"
    assert float(pair.rk) == float(pair.rda) == float(pair.rp) == float(pair.rg) == 1.0

    def f(t, y):
        x, v = y
        ph = omega * t
        c, s = math.cos(ph), math.sin(ph)
        kk = k[0] + k[1] * c + k[2] * s
        ll = lam[0] + lam[1] * c + lam[2] * s
        g = ll * ll * (1 + eta)
        fb = x - 1.0 if x > 1.0 else (x + 1.0 if x < -1.0 else 0.0)
        edd = -(omega**2) * (e[1] * c + e[2] * s)
        a = (tp + tg) * ll - edd - 2 * zeta * g * v - kk * g * fb / (1 + eta)
        return [v, a]

    return f


def _timed(f):
    """``(wall s, cpu s, result)`` of one call, blocking on JAX results."""
    w, c = time.perf_counter(), time.process_time()
    out = jax.block_until_ready(f())
    return time.perf_counter() - w, time.process_time() - c, out


def accuracy(pair, fast, n_ref=20, omega=0.95):
    """Errors against the reference of ours (rk8-switch, Dopri8) and of LSODA per tolerance."""
    T = 2 * np.pi / omega
    y_att = np.asarray(hj.steady_state(pair, omega, n_transient=300, n_record=1, samples_per_period=1).y_final)
    f_np = numpy_rhs(pair, omega)
    vf = jax.jit(lambda t, y: pair.vector_field(t, y, omega))
    for t_, y_ in ((0.3, np.array([1.3, 0.2])), (1.1, np.array([-1.4, -0.5])), (2.0, np.array([0.2, 0.9]))):
        assert np.allclose(f_np(t_, y_), np.asarray(vf(t_, y_)), rtol=1e-12, atol=1e-12)
    ts = np.arange(n_ref + 1) * T
    ref, n_events = scipy_reference(f_np, y_att, ts, switches=[(0, 1.0), (0, -1.0)])
    err = {}
    for name, opts in (("rk8-switch", fast), ("dopri8", hj.IntegrationOptions())):
        ss = hj.steady_state(pair, omega, y_att, opts, n_transient=0, n_record=n_ref, samples_per_period=1)
        err[name] = float(np.abs(np.vstack([ss.y, ss.y_final[None]]) - ref).max())
    lsoda = {}
    for tol in (1e-7, 1e-8, 1e-9, 1e-10, 1e-11, 1e-12):
        sol = solve_ivp(f_np, (0, ts[-1]), y_att, method="LSODA", rtol=tol, atol=tol, t_eval=ts)
        lsoda[tol] = float(np.abs(sol.y.T - ref).max())
    return err, lsoda, n_events


def lsoda_point(pair, omega, tol, n_transient, n_record, spp, y0):
    f = numpy_rhs(pair, omega)
    T = 2 * np.pi / omega
    t_end = (n_transient + n_record) * T
    t_eval = np.minimum(n_transient * T + np.arange(n_record * spp + 1) * T / spp, t_end)
    sol = solve_ivp(f, (0, t_end), y0, method="LSODA", rtol=tol, atol=tol, t_eval=t_eval)
    assert sol.success, sol.message
    return sol


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--omegas", type=int, default=64, help="Ω points of the diagram (0.2 .. 2.5)")
    ap.add_argument("--ics", type=int, default=2, help="initial states per Ω")
    ap.add_argument("--transient", type=int, default=300, help="transient periods per point")
    ap.add_argument("--record", type=int, default=24, help="recorded periods per point")
    ap.add_argument("--samples", type=int, default=16, help="samples per recorded period")
    ap.add_argument("--sequential", type=int, default=16, help="Ω points of the sequential sweep")
    ap.add_argument("--scipy-points", type=int, default=4, help="Ω points LSODA is timed on")
    args = ap.parse_args()

    pair = hj.preset("ch3-baseline")
    print(f"devices: {jax.devices()}")
    fast = hj.IntegrationOptions(
        solver="rk8-switch", n_transient=args.transient, n_record=args.record, samples_per_period=args.samples
    )

    # accuracy: ours and LSODA against the event-restarted DOP853 reference
    err, lsoda, n_events = accuracy(pair, fast)
    matched = [tol for tol, e in lsoda.items() if e <= err["rk8-switch"]]
    tol = matched[0] if matched else min(lsoda, key=lsoda.get)
    print(f"accuracy, 20 periods at Ω=0.95 from the attractor ({n_events} crossings), max state error:")
    print(
        f"  rk8-switch ({fast.steps_per_period} steps/period) {err['rk8-switch']:.1e}; "
        f"dopri8 rtol 1e-10 {err['dopri8']:.1e}"
    )
    print("  LSODA " + ", ".join(f"rtol=atol={t:g}: {e:.1e}" for t, e in lsoda.items()))
    note = "equal or better accuracy" if matched else "LSODA's most accurate; still less accurate than ours"
    print(f"  LSODA compared at rtol=atol={tol:g} ({note})")

    # LSODA per point
    pts = np.linspace(0.2, 2.5, args.scipy_points)
    w_sc = c_sc = 0.0
    for w in pts:
        dw, dc, _ = _timed(lambda: lsoda_point(pair, w, tol, args.transient, args.record, args.samples, [1.175, 0.0]))
        w_sc, c_sc = w_sc + dw, c_sc + dc
    w_sc, c_sc = w_sc / len(pts), c_sc / len(pts)
    periods = args.transient + args.record
    print(
        f"scipy LSODA: {w_sc * 1e3:.0f} ms wall, {c_sc * 1e3:.0f} ms cpu per point "
        f"({periods} periods, mean of {len(pts)})"
    )

    # ours, sequential sweep (one Ω after the other, each from the previous end state)
    grid = np.linspace(0.2, 2.5, args.sequential)
    # chunks of 2 points: the warm-up call compiles the same scan the timed call runs
    sweep = lambda g: hj.sequential_sweep(pair, g, options=fast, chunk_size=2).rms
    dw, dc, _ = _timed(lambda: sweep(grid[:2]))
    print(f"ours sequential: compile {dw:.1f} s")
    w_seq, c_seq, _ = _timed(lambda: sweep(grid))
    w_seq, c_seq = w_seq / len(grid), c_seq / len(grid)
    print(f"ours sequential: {w_seq * 1e3:.1f} ms wall, {c_seq * 1e3:.1f} ms cpu per point ({len(grid)} points)")

    # ours, batched: the bifurcation diagram (every Ω from every initial state at once)
    omegas = jnp.linspace(0.2, 2.5, args.omegas)
    y0s = jnp.array([[1.175, 0.0], [-1.5, 0.5], [3.0, -1.0], [0.0, 2.0]])[: args.ics]
    if args.ics > len(y0s):
        raise SystemExit(f"--ics at most {len(y0s)}")
    n_pts = args.omegas * args.ics
    # The diagram runs once, end to end; its compile time is that of the same call on 2 Ω
    # (the same program at another batch size), and the run time the difference.
    w_comp, c_comp, _ = _timed(lambda: hj.bifurcation_diagram(pair, omegas[:2], y0s, fast).rms)
    w_first, c_first, res = _timed(lambda: hj.bifurcation_diagram(pair, omegas, y0s, fast))
    w_bat, c_bat = w_first - w_comp, c_first - c_comp
    print(
        f"ours batched diagram {args.omegas} Ω x {args.ics} states x {periods} periods, end to end "
        f"{w_first:.1f} s wall, {c_first:.1f} s cpu (compile about {w_comp:.1f} s wall); all ok: {bool(np.all(res.ok))}"
    )
    per = np.asarray(res.period)
    print(f"  periods found: {dict(zip(*np.unique(per, return_counts=True)))} (0 = aperiodic)")
    w_pp, c_pp = w_bat / n_pts, c_bat / n_pts
    print(f"  {w_pp * 1e3:.2f} ms wall, {c_pp * 1e3:.2f} ms cpu per point")
    print(f"  LSODA for the same diagram (per point x {n_pts}): {w_sc * n_pts:.0f} s wall, {c_sc * n_pts:.0f} s cpu")

    print(f"RATIO LSODA / ours per point, sequential sweep: {w_sc / w_seq:.1f}x wall, {c_sc / c_seq:.1f}x cpu")
    print(
        f"RATIO LSODA / ours per point, batched diagram:  {w_sc / w_pp:.1f}x wall, "
        f"{c_sc / c_pp:.1f}x cpu (target >= 10x)"
    )
    print(
        f"RATIO LSODA / ours, diagram end to end incl. compile: {w_sc * n_pts / w_first:.1f}x wall, "
        f"{c_sc * n_pts / c_first:.1f}x cpu"
    )


if __name__ == "__main__":
    main()
