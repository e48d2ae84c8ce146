"""Cost of exact sensitivities and of batched parametric solves, as ratios measured in one run.

1. All reverse-mode sensitivities of one response (RMS of the baseline pair at Ω = 1.5, R = 16)
   against every model parameter, versus one converged solve from the same start. The
   differentiated call includes its own solve, so the ratio is (solve + adjoint) / solve.
   Forward mode over the same parameters is shown for comparison.
2. One batched (vmapped) call of `solve_hbm` and of `continuation` over B parameter sets
   versus the Python loop over the same sets with the same compiled single-set function.

    python benchmarks/bench_design.py [--harmonics 16] [--batch 32] [--repeats 5]
"""

import argparse
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import hypoidjax as hj
from hypoidjax._workflows import batch as B
from hypoidjax._workflows.sensitivity import float_leaves_as_arrays, response, solve_periodic


def best_of(fn, repeats):
    out = fn()
    jax.block_until_ready(out)
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(fn())
        ts.append(time.perf_counter() - t)
    return min(ts)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--harmonics", type=int, default=16)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    system = float_leaves_as_arrays(hj.preset("ch3-baseline"))
    hb = hj.HarmonicBalance(args.harmonics)
    omega = jnp.asarray(1.5)
    x0 = hb.initial_coeffs(system)

    solve = eqx.filter_jit(lambda s: hj.solve_hbm(s, omega, hb, x0).coeffs)

    def rms(s):
        sol = solve_periodic(s, omega, hb, x0)
        return response(s, hb, sol.coeffs, sol.omega, "rms")

    diff, static = eqx.partition(system, eqx.is_inexact_array)
    n_params = sum(np.size(a) for a in jax.tree_util.tree_leaves(diff))
    rev = eqx.filter_jit(lambda d: jax.value_and_grad(lambda d: rms(eqx.combine(d, static)))(d))
    fwd = eqx.filter_jit(lambda d: jax.jacfwd(lambda d: rms(eqx.combine(d, static)))(d))
    t_solve = best_of(lambda: solve(system), args.repeats)
    t_rev = best_of(lambda: rev(diff), args.repeats)
    t_fwd = best_of(lambda: fwd(diff), args.repeats)
    print(f"sensitivities of RMS at Ω = 1.5, R = {args.harmonics}, {n_params} parameter scalars")
    print(f"  one converged solve (linear start)      {1e3 * t_solve:8.2f} ms")
    print(f"  reverse mode, all parameters (+ solve)  {1e3 * t_rev:8.2f} ms   ratio {t_rev / t_solve:5.2f}x a solve")
    print(f"  forward mode, all parameters (+ solve)  {1e3 * t_fwd:8.2f} ms   ratio {t_fwd / t_solve:5.2f}x a solve")

    b = args.batch
    grid = np.column_stack([np.linspace(0.02, 0.08, b), np.linspace(0.08, 0.2, b)])
    stacked = B.parameter_grid(system, lambda s: (s.zeta, s.Tp), grid)
    hb8 = hj.HarmonicBalance(8)
    batched = eqx.filter_jit(lambda st: B.batched_solve_hbm(st, omega, hb8).coeffs)
    single = eqx.filter_jit(lambda s: hj.solve_hbm(s, omega, hb8, damped_fallback=False).coeffs)
    members = [B.unstack(stacked, i) for i in range(b)]
    t_b = best_of(lambda: batched(stacked), args.repeats)
    t_l = best_of(lambda: [single(m) for m in members], args.repeats)
    print(
        f"solve_hbm over {b} parameter sets (R = 8): batched {1e3 * t_b:8.2f} ms, loop {1e3 * t_l:8.2f} ms, "
        f"loop/batched {t_l / t_b:5.2f}x"
    )

    bc = min(b, 8)
    st_c = B.parameter_grid(system, lambda s: (s.zeta, s.Tp), grid[:bc])
    kw = dict(harmonics=8, max_points=120, stability=False)
    members_c = [B.unstack(st_c, i) for i in range(bc)]
    t_bc = best_of(lambda: B.batched_continuation(st_c, 1.2, 2.4, **kw).rms, 1)
    t_lc = best_of(lambda: [hj.continuation(m, 1.2, 2.4, locate=False, **kw).rms for m in members_c], 1)
    print(
        f"continuation over {bc} parameter sets (R = 8, Ω 1.2-2.4): batched {t_bc:6.2f} s, loop {t_lc:6.2f} s, "
        f"loop/batched {t_lc / t_bc:5.2f}x"
    )


if __name__ == "__main__":
    main()
