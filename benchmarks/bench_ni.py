"""Benchmark: the baseline NI sweep against scipy LSODA per point (equal accuracy) and against
the HBM branch over the same range. Prints the ratios measured in this run.

    python benchmarks/bench_ni.py              # 24 Ω points x 400 periods (ratios per point)
    python benchmarks/bench_ni.py --points 231 # the issue's full 231-point sweep

Equal accuracy: both integrators are measured against the event-restarted DOP853 reference
(rtol 1e-12, `hypoidjax.scipy_reference`) over 20 periods on the Ω = 0.95 attractor, and
LSODA gets the loosest tolerance of a ladder whose error is not larger than ours. scipy
integrates a plain NumPy/`math` right-hand side of eq 3.31a (no JAX dispatch per call), so
the comparison is not handicapped by call overhead. All timings exclude compilation (a
warm-up call of the same shapes runs first).
"""

import argparse
import math
import time

import jax
import jax.numpy as jnp
import numpy as np
from scipy.integrate import solve_ivp

import hypoidjax as hj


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


def _time(f, repeat=1):
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        out = f()
        jax.block_until_ready(out)
        best = min(best, time.perf_counter() - t)
    return best, out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=24)
    ap.add_argument("--periods", type=int, default=400)
    ap.add_argument("--scipy-points", type=int, default=3)
    ap.add_argument("--rtol", type=float, default=1e-9, help="our integrator tolerance (rtol = atol)")
    args = ap.parse_args()

    pair = hj.preset("ch3-baseline")
    print(f"devices: {jax.devices()}")

    # ---- accuracy: ours and LSODA against the event-restarted DOP853 reference
    om, n_ref = 0.95, 20
    T = 2 * np.pi / om
    y_att = np.asarray(hj.steady_state(pair, om, n_transient=300, n_record=1, samples_per_period=1).y_final)
    f_np = numpy_rhs(pair, om)
    vf = jax.jit(lambda t, y: pair.vector_field(t, y, om))
    for t_, y_ in ((0.3, np.array([1.3, 0.2])), (1.1, np.array([-1.4, -0.5])), (2.0, np.array([0.2, 0.9]))):
        assert np.allclose(f_np(t_, y_), np.asarray(vf(t_, y_)), rtol=1e-12, atol=1e-12)
    ts = np.arange(n_ref + 1) * T
    ref, _ = hj.scipy_reference(f_np, y_att, ts, switches=[(0, 1.0), (0, -1.0)])
    ss = hj.steady_state(
        pair, om, y_att, n_transient=0, n_record=n_ref, samples_per_period=1, rtol=args.rtol, atol=args.rtol
    )
    err_ours = np.abs(np.vstack([ss.y, ss.y_final[None]]) - ref).max()
    lsoda_tol, err_lsoda = None, None
    for tol in (1e-7, 1e-8, 1e-9, 1e-10, 1e-11, 1e-12):
        sol = solve_ivp(f_np, (0, ts[-1]), y_att, method="LSODA", rtol=tol, atol=tol, t_eval=ts)
        err = np.abs(sol.y.T - ref).max()
        if err <= err_ours:
            lsoda_tol, err_lsoda = tol, err
            break
        lsoda_tol, err_lsoda = tol, err
    print(
        f"accuracy over {n_ref} periods at Ω={om}: ours (Dopri8, rtol={args.rtol:g}) {err_ours:.2e}; "
        f"LSODA rtol={lsoda_tol:g} {err_lsoda:.2e}"
    )

    # ---- our NI sweep
    grid = np.linspace(0.2, 2.5, args.points)
    n_t, n_r, spp = args.periods - 50, 50, 32
    kw = dict(n_transient=n_t, n_record=n_r, samples_per_period=spp, rtol=args.rtol, atol=args.rtol)
    hj.sequential_sweep(pair, grid[:2].copy() + 0.0, **kw, chunk_size=2)  # compile (chunk of 2)
    t_ours, res = _time(lambda: hj.sequential_sweep(pair, grid, **kw, chunk_size=2).rms)
    per_point_ours = t_ours / args.points
    print(
        f"ours: {args.points} points x {args.periods} periods in {t_ours:.2f} s ({per_point_ours * 1e3:.1f} ms/point)"
    )

    # ---- the same points batched (vmap over Ω, one initial state each: a bifurcation diagram)
    y0s = jnp.array([[1.175, 0.0]])
    try:
        hj.bifurcation_diagram(pair, grid, y0s, **kw)  # compile
        t_batch, _ = _time(lambda: hj.bifurcation_diagram(pair, grid, y0s, **kw).rms)
        per_point_batch = t_batch / args.points
        print(f"ours batched (vmap over Ω): {t_batch:.2f} s ({per_point_batch * 1e3:.1f} ms/point)")
    except Exception as e:  # known issue: see the closing note of issue 3 part 1
        per_point_batch = float("nan")
        print(f"ours batched: FAILED ({type(e).__name__}: {str(e).splitlines()[0][:120]})")

    # ---- scipy LSODA per point at equal accuracy (same periods, dense output at the same samples)
    pts = np.linspace(0.2, 2.5, args.scipy_points)
    t_sc = 0.0
    for w in pts:
        f = numpy_rhs(pair, w)
        Tw = 2 * np.pi / w
        t_eval = n_t * Tw + np.arange(n_r * spp) * Tw / spp
        t0 = time.perf_counter()
        sol = solve_ivp(
            f, (0, args.periods * Tw), [1.175, 0.0], method="LSODA", rtol=lsoda_tol, atol=lsoda_tol, t_eval=t_eval
        )
        t_sc += time.perf_counter() - t0
        assert sol.success
    per_point_sc = t_sc / len(pts)
    print(f"scipy LSODA (rtol={lsoda_tol:g}): {per_point_sc * 1e3:.1f} ms/point (mean of {len(pts)} points)")
    print(f"RATIO scipy LSODA / ours per point, sequential sweep: {per_point_sc / per_point_ours:.1f}x (target >= 10x)")
    print(
        f"RATIO scipy LSODA / ours per point, batched diagram:  {per_point_sc / per_point_batch:.1f}x (target >= 10x)"
    )

    # ---- HBM branch over the same range (the lead's continuation)
    if hasattr(hj, "continuation"):
        hbm = lambda: hj.continuation(pair, 0.2, 2.5).rms
        _time(hbm)  # compile
        t_hbm, _ = _time(hbm, repeat=2)
        full = per_point_ours * 231
        print(f"HBM branch 0.2..2.5 (continuation defaults, with Floquet stability): {t_hbm:.2f} s")
        print(
            f"RATIO our NI sweep (231 points x {args.periods} periods, extrapolated from "
            f"{args.points} points) / HBM branch: {full / t_hbm:.0f}x (target >= 300x)"
        )
    else:
        print("HBM ratio: hypoidjax.continuation not available in this build; not measured.")


if __name__ == "__main__":
    main()
