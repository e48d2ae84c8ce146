"""Core timings, measured in one run (ratios are what to compare on a shared machine).

1. The ch3 baseline branch (Ω 0.2-2.5, with stability) at R = 8, 16, 32: points, compile
   (the three programs' in full, and their wall time) and solve seconds from
   `timed_continuation` (compiled ahead of time, solved once), ms per point.
2. Resolution: the default step control against the same loop with only the Newton-count
   step rule (the previous behaviour: no Ω cap, no turn or solution-change targets).
3. Per Ω point: HBM + Floquet against a scipy `solve_ivp` steady state (LSODA on a NumPy
   right-hand side, 200 transient + 20 recorded periods, rtol 1e-10) on a sample of the
   branch's points, and the whole branch against scipy at the same resolution (extrapolated);
   the ratio also in process CPU time.
4. Whole processes: `python -c` running the branch the way `hypoidjax frf` does (compilation
   cache on, `timed_continuation`), cold (empty cache) and repeated.
5. Floquet steps: the switch-split Magnus product against 1024 steps along the branch.
6. The locator's work on the R = 16 branch: rounds and search iterations (deterministic: the
   measure to compare its versions by on a noisy machine).

    python benchmarks/bench_core.py [--scipy-points 6] [--skip-processes]
"""

import argparse
import os
import pathlib
import subprocess
import sys
import tempfile
import time

import jax
import numpy as np
import scipy.integrate

import hypoidjax as hj


sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

LEGACY_STEPS = dict(max_step_omega=1e9, turn_deg=35.0, max_rel_change=1e9, locate=False)

PROCESS = """
import time; t0 = time.perf_counter()
import hypoidjax as hj
cache = hj.enable_compilation_cache()
branch, t = hj.timed_continuation(hj.preset("ch3-baseline"), 0.2, 2.5, harmonics=16)
wall = time.perf_counter() - t0
print(len(branch), round(t["compile_s"], 3), round(t["solve_s"], 3), cache["reused"], round(wall, 3))
"""


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    jax.block_until_ready(out)
    return out, time.perf_counter() - t0


def cpu_timed(fn):
    """``(wall s, process CPU s)`` of one run: the CPU time counts every thread of this
    process (XLA may run a program's independent operations on both cores) and not the time
    other tenants of a shared machine take from it."""
    t0, c0 = time.perf_counter(), time.process_time()
    jax.block_until_ready(fn())
    return time.perf_counter() - t0, time.process_time() - c0


def scipy_steady_state(pair, omega, n_transient=200, n_record=20):
    """LSODA steady state (rtol 1e-10, the tolerance that matches our NI accuracy in
    `bench_ni.py`) on a plain NumPy right-hand side, so no JAX dispatch is timed.
    Returns ``(wall s, process CPU s, solution)``."""
    from bench_ni import numpy_rhs

    rhs = numpy_rhs(pair, omega)
    period = 2 * np.pi / omega
    y0 = np.array([float(pair.reference_state()[0]), 0.0])
    t0, c0 = time.perf_counter(), time.process_time()
    sol = scipy.integrate.solve_ivp(
        rhs, (0, (n_transient + n_record) * period), y0, method="LSODA", rtol=1e-10, atol=1e-10
    )
    return time.perf_counter() - t0, time.process_time() - c0, sol


def locator_work(pair) -> tuple[int, int]:
    """``(rounds, search iterations)`` of the R = 16 branch's locator: its compiled round
    (`_locate_round`) wrapped to count them (the iterations of the searches that finish)."""
    from hypoidjax._solvers import continuation as C

    counts, inner = [0, 0], C._locate_round

    def counted(*args):
        out = inner(*args)
        status, iterations = np.asarray(out[3]), np.asarray(out[1])
        counts[0] += 1
        counts[1] += int(iterations[status == 2].sum())
        return out

    C._locate_round = counted
    try:
        hj.continuation(pair, 0.2, 2.5, harmonics=16)
    finally:
        C._locate_round = inner
    return counts[0], counts[1]


def run_process(env) -> tuple[float, str]:
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", PROCESS], env={**os.environ, **env}, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    return wall, (out.stdout.strip().splitlines() or [out.stderr.strip()[-200:]])[-1]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scipy-points", type=int, default=6)
    ap.add_argument("--skip-processes", action="store_true")
    args = ap.parse_args()
    pair = hj.preset("ch3-baseline")

    # compile s: the three programs' compiles in full; compile wall s: the wall time they took
    # (the multipliers' and the locator's run in threads beside the loop's).
    print(
        f"{'R':>4} {'n':>6} {'points':>7} {'compile s':>10} {'compile wall s':>15} {'solve s':>8} {'locate s':>9} "
        f"{'ms/point':>9}"
    )
    for r in (8, 16, 32):
        b, t = hj.timed_continuation(pair, 0.2, 2.5, harmonics=r)
        runs = [cpu_timed(lambda: hj.continuation(pair, 0.2, 2.5, harmonics=r).omega) for _ in range(2)]
        warm = min(wall for wall, _ in runs)
        n = len(b)
        print(
            f"{r:4d} {b.hb.n_samples:6d} {n:7d} {t['compile_s']:10.2f} {t['compile_s'] - t['overlap_s']:15.2f} "
            f"{warm:8.3f} {t['locate_s']:9.3f} "
            f"{1e3 * warm / n:9.2f}"
        )
        if r == 16:
            warm16, b16 = warm, b
            wall_b, cpu_b = min(runs, key=lambda x: x[1])  # the run of least CPU time, and its wall time

    legacy = hj.continuation(pair, 0.2, 2.5, harmonics=16, **LEGACY_STEPS)
    _, t_legacy = min(
        (timed(lambda: hj.continuation(pair, 0.2, 2.5, harmonics=16, **LEGACY_STEPS).omega) for _ in range(2)),
        key=lambda x: x[1],
    )
    d_new, d_old = b16.to_numpy(), legacy.to_numpy()
    print(
        f"resolution (R=16): default {len(b16)} points, max |ΔΩ| {np.abs(np.diff(d_new['omega'])).max():.4f}, "
        f"{warm16:.3f} s with locating; Newton-count rule only {len(legacy)} points, max |ΔΩ| "
        f"{np.abs(np.diff(d_old['omega'])).max():.4f}, {t_legacy:.3f} s; ratio {warm16 / t_legacy:.2f}x time, "
        f"{len(b16) / len(legacy):.2f}x points"
    )
    folds = ", ".join(f"{float(p.omega):.6f}" for p in b16.bifurcations("fold"))
    pds = ", ".join(f"{float(p.omega):.6f}" for p in b16.bifurcations("period-doubling"))
    pk = b16.peak()
    print(
        f"located (R=16): folds {folds}; period doublings {pds}; "
        f"peak RMS {float(pk.rms):.6f} at Ω {float(pk.omega):.6f}"
    )
    pd_ranges = [(round(a, 6), round(c, 6)) for a, c in b16.unstable_ranges("period-doubling")]
    print(f"unstable period-doubling ranges: {pd_ranges}")
    rounds, iters = locator_work(pair)
    print(f"locator (R=16): {rounds} rounds, {iters} search iterations (corrected curve points) in all")

    # Per Newton iteration: one fixed-Ω solve from a perturbed converged point.
    hb = b16.hb
    i = int(np.argmax(d_new["rms"]))
    c, w = b16.coeffs[i], b16.omega[i]
    guess = c * (1 + 1e-3)
    solve = lambda: hj.solve_hbm(pair, w, hb, guess, damped_fallback=False).coeffs
    timed(solve)
    sol = hj.solve_hbm(pair, w, hb, guess, damped_fallback=False)
    _, t_newton = min((timed(solve) for _ in range(5)), key=lambda x: x[1])
    iters = int(sol.iterations)
    print(f"R=16 Newton: {iters} iterations, {1e3 * t_newton / max(iters, 1):.3f} ms per iteration")

    # Against scipy steady states over a sample of the same Ω points.
    pick = np.linspace(0, len(d_new["omega"]) - 1, args.scipy_points).astype(int)
    lsoda = [scipy_steady_state(pair, float(d_new["omega"][k])) for k in pick]
    per_point_scipy = float(np.mean([r[0] for r in lsoda]))
    per_point_hbm = warm16 / len(d_new["omega"])
    print(
        f"scipy LSODA steady state: {per_point_scipy:.3f} s per point (mean of {len(pick)}); "
        f"HBM+Floquet+locating: {1e3 * per_point_hbm:.2f} ms per point; ratio {per_point_scipy / per_point_hbm:.0f}x; "
        f"branch at the same resolution: scipy ≈ {per_point_scipy * len(d_new['omega']):.0f} s vs {warm16:.2f} s"
    )
    # The same ratio in process CPU time (LSODA runs on one thread; the branch's CPU above its
    # wall time is XLA running independent operations of a program on both cores).
    cpu_scipy = float(np.mean([r[1] for r in lsoda]))
    n16 = len(d_new["omega"])
    print(
        f"in CPU time: LSODA {cpu_scipy:.3f} s per point, branch {1e3 * cpu_b / n16:.2f} ms per point "
        f"(CPU/wall {cpu_b / wall_b:.2f}); ratio {cpu_scipy / (cpu_b / n16):.0f}x"
    )

    if not args.skip_processes:
        with tempfile.TemporaryDirectory() as tmp:
            env = {"HYPOIDJAX_CACHE_DIR": tmp, "HYPOIDJAX_NO_CACHE": ""}
            walls = [run_process(env) for _ in range(3)]
        print("whole process (points, compile s, solve s, cache reused, in-process s):")
        for k, (wall, line) in enumerate(walls):
            print(f"  {'cold' if k == 0 else 'repeat'}: {wall:.2f} s wall  [{line}]")
        print(f"  repeated / cold wall: {min(w for w, _ in walls[1:]) / walls[0][0]:.2f}")

    # Floquet steps: the switch-split Magnus product against 1024 steps along the branch.
    idx = np.linspace(0, len(d_new["omega"]) - 1, 25).astype(int)

    def lead(ns):
        return np.array(
            [
                np.max(np.abs(hj.floquet(pair, hb, d_new["coeffs"][k], d_new["omega"][k], n_steps=ns).multipliers))
                for k in idx
            ]
        )

    ref = lead(1024)
    errs = {ns: float(np.max(np.abs(lead(ns) - ref) / ref)) for ns in (16, 32, 64, 128)}
    print(
        "Floquet steps vs 1024 (max rel. error of |mu|max over 25 points): "
        + ", ".join(f"{k}: {v:.1e}" for k, v in errs.items())
    )


if __name__ == "__main__":
    main()
