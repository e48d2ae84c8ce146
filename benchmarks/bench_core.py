"""Core timings, measured in one run: compile and warm time of the baseline branch
(Ω 0.2-2.5, with stability) at R = 8, 16, 32; the cost per Newton iteration; and the ratio
per Ω point against scipy `solve_ivp` steady states (LSODA on a NumPy right-hand side,
200 transient + 20 recorded periods, rtol 1e-10) on a sample of the branch's points.

    python benchmarks/bench_core.py [--scipy-points 6]
"""

import argparse
import pathlib
import sys
import time

import jax
import numpy as np
import scipy.integrate

import hypoidjax as hj


sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    jax.block_until_ready(out)
    return out, time.perf_counter() - t0


def scipy_steady_state(pair, omega, n_transient=200, n_record=20):
    """LSODA steady state (rtol 1e-10, the tolerance that matches our NI accuracy in
    `bench_ni.py`) on a plain NumPy right-hand side, so no JAX dispatch is timed."""
    from bench_ni import numpy_rhs

    rhs = numpy_rhs(pair, omega)
    period = 2 * np.pi / omega
    y0 = np.array([float(pair.reference_state()[0]), 0.0])
    t0 = time.perf_counter()
    sol = scipy.integrate.solve_ivp(
        rhs, (0, (n_transient + n_record) * period), y0, method="LSODA", rtol=1e-10, atol=1e-10
    )
    return time.perf_counter() - t0, sol


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scipy-points", type=int, default=6)
    args = ap.parse_args()
    pair = hj.preset("ch3-baseline")
    print(f"{'R':>4} {'n':>6} {'points':>7} {'compile s':>10} {'warm s':>8} {'ms/point':>9}")
    warm16 = None
    for r in (8, 16, 32):
        run = lambda: hj.continuation(pair, 0.2, 2.5, harmonics=r).omega
        _, first = timed(run)
        b = hj.continuation(pair, 0.2, 2.5, harmonics=r)
        _, warm = min((timed(run) for _ in range(3)), key=lambda x: x[1])
        n = len(b)
        print(f"{r:4d} {b.hb.n_samples:6d} {n:7d} {first - warm:10.2f} {warm:8.3f} {1e3 * warm / n:9.2f}")
        if r == 16:
            warm16, b16 = warm, b

    # Per Newton iteration: one fixed-Ω solve from a perturbed converged point.
    hb = b16.hb
    i = int(np.argmax(np.asarray(b16.rms[: len(b16)])))
    c, w = b16.coeffs[i], b16.omega[i]
    guess = c * (1 + 1e-3)
    solve = lambda: hj.solve_hbm(pair, w, hb, guess, damped_fallback=False).coeffs
    timed(solve)
    sol = hj.solve_hbm(pair, w, hb, guess, damped_fallback=False)
    _, t_newton = min((timed(solve) for _ in range(5)), key=lambda x: x[1])
    iters = int(sol.iterations)
    print(f"R=16 Newton: {iters} iterations, {1e3 * t_newton / max(iters, 1):.3f} ms per iteration")

    # Floquet steps: the switch-split Magnus product against 1024 steps along the branch.
    d16 = b16.to_numpy()
    idx = np.linspace(0, len(d16["omega"]) - 1, 25).astype(int)

    def lead(ns):
        return np.array(
            [
                np.max(np.abs(hj.floquet(pair, hb, d16["coeffs"][k], d16["omega"][k], n_steps=ns).multipliers))
                for k in idx
            ]
        )

    ref = lead(1024)
    errs = {ns: float(np.max(np.abs(lead(ns) - ref) / ref)) for ns in (16, 32, 64, 128)}
    print(
        "Floquet steps vs 1024 (max rel. error of |mu|max over 25 points): "
        + ", ".join(f"{k}: {v:.1e}" for k, v in errs.items())
    )

    # Against scipy steady states over a sample of the same Ω points.
    d = b16.to_numpy()
    pick = np.linspace(0, len(d["omega"]) - 1, args.scipy_points).astype(int)
    times = [scipy_steady_state(pair, float(d["omega"][k]))[0] for k in pick]
    per_point_scipy = float(np.mean(times))
    per_point_hbm = warm16 / len(d["omega"])
    print(
        f"scipy LSODA steady state: {per_point_scipy:.3f} s per point (mean of {len(pick)}); "
        f"HBM+Floquet: {1e3 * per_point_hbm:.2f} ms per point; ratio {per_point_scipy / per_point_hbm:.0f}x"
    )


if __name__ == "__main__":
    main()
