"""The 14-DOF geared rotor's branch, measured in one run against three references.

- **condensed**: the light-load Table 5.1 rotor (orbit-averaged bearings, backlash) continued
  over mesh frequency 20-800 Hz with Floquet stability at every point, by
  `CondensedHarmonicBalance` (Newton on the 2 mesh coordinates' harmonics); cold (compile
  and run) and warm (best of the repeats).
- **(a) pair**: the 1-DOF ch3 baseline pair's branch (Ω 0.2-2.5) with stability at the same R.
- **(b) full**: the uncondensed 14-DOF harmonic balance (`HarmonicBalance`, all 14 DOFs'
  harmonics) on the first `--full-points` points of its branch, against the condensed solver
  on its first points, warm. The two step sequences differ: the arclength and the relative
  change that control the step are measured in different unknowns (every DOF's harmonics
  against the mesh coordinates'), so the points are not the same (their Ω differ by up to
  the printed value) and the ratio compares the cost of the same number of points: with
  Floquet and locating, with Floquet alone, and the harmonic balance alone; the best of
  `--interleaved` runs of each, full and condensed in alternation. Then both over the whole
  band with Floquet and locating (the best of `--band-rounds` alternating runs), per branch
  and per point (the first points, at the lowest frequencies, are the uncondensed solver's
  cheapest, so the two comparisons differ).
- **whole branch**: the condensed branch with the harmonic balance alone, with Floquet, and
  with locating too, the best of `--interleaved` runs of each in alternation.
- **(c) NI**: `steady_state` (Dopri8, rtol = atol = 1e-10, `--ni-transient` transient +
  10 recorded mesh periods) at `--ni-points` frequencies of the branch, warm (the best of two
  at each, in alternation with runs of the branch), their mean scaled to the branch's number
  of points, against the best warm time of the condensed branch.

- **(d) Floquet paths**: the exact piecewise-constant monodromy (this rotor's mesh has
  constant coefficients) against the structured collocation, per point and in accuracy
  against the dense Magnus product at 2048 steps.
- **(e) branch Floquet**: the multipliers of the whole branch as `continuation` computes them
  (`branch_multipliers`: one eigendecomposition for the points that stay in one contact
  state) against a per-point monodromy loop, `--floquet-rounds` interleaved rounds.

    python benchmarks/bench_rotor.py [--harmonics 8] [--full-points 30] [--ni-points 3] [--dense-points 40]
        [--floquet-rounds 10] [--interleaved 7] [--band-rounds 3]
"""

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

import hypoidjax as hj
from hypoidjax._solvers.condensed import CondensedHarmonicBalance
from hypoidjax._solvers.hbm import HarmonicBalance
from hypoidjax._systems.rotor_presets import table_5_1_rotor


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    jax.block_until_ready(out)
    return out, time.perf_counter() - t0


def best(fn, repeats):
    return min(timed(fn)[1] for _ in range(repeats))


def best_interleaved(fns, repeats):
    """The best of `repeats` runs of each of `fns`, run in alternation (this machine's speed
    drifts by up to 1.5x within minutes: a ratio of two separate bests can be off by that)."""
    times = [[] for _ in fns]
    for _ in range(repeats):
        for t, fn in zip(times, fns):
            t.append(timed(fn)[1])
    return [min(t) for t in times]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--harmonics", type=int, default=8)
    ap.add_argument("--full-points", type=int, default=30)
    ap.add_argument("--ni-points", type=int, default=3)
    ap.add_argument("--ni-transient", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--interleaved", type=int, default=7, help="alternating repeats of (b) and the whole branch")
    ap.add_argument("--band-rounds", type=int, default=3, help="alternating runs of the whole-band full/condensed pair")
    ap.add_argument("--dense-points", type=int, default=40)
    ap.add_argument("--floquet-rounds", type=int, default=10)
    args = ap.parse_args()
    r = args.harmonics
    rotor = table_5_1_rotor(load="light", bearings="ti")
    lo, hi = float(rotor.hz_to_omega(20.0)), float(rotor.hz_to_omega(800.0))

    def branch(hb, max_points=2000, **kw):
        return lambda: hj.continuation(rotor, lo, hi, hb=hb, max_points=max_points, **kw)

    cond = CondensedHarmonicBalance(r)
    b, cold = timed(lambda: branch(cond)())
    warm = best(lambda: branch(cond)().omega, args.repeats)
    n = len(b)
    print(
        f"rotor condensed R={r}: {n} points, {b.result_message()}, folds (Hz) "
        f"{[round(float(rotor.omega_to_hz(w)), 1) for w in b.turning_points()]}"
    )
    print(f"  cold {cold:.2f} s, warm {warm:.3f} s ({1e3 * warm / n:.2f} ms/point)")

    pair = hj.preset("ch3-baseline")
    run_pair = lambda: hj.continuation(pair, 0.2, 2.5, harmonics=r).omega
    _, pair_cold = timed(run_pair)
    pair_warm = best(run_pair, args.repeats)
    pb = hj.continuation(pair, 0.2, 2.5, harmonics=r)
    npair = len(pb)
    print(
        f"(a) pair R={r}: {npair} points, cold {pair_cold:.2f} s, warm {pair_warm:.3f} s "
        f"({1e3 * pair_warm / npair:.2f} ms/point)"
    )
    print(
        f"    rotor/pair warm: {warm / pair_warm:.1f}x per branch, "
        f"{(warm / n) / (pair_warm / npair):.1f}x per point; cold {cold / pair_cold:.1f}x"
    )

    k = args.full_points
    full = HarmonicBalance(r)
    _, full_cold = timed(lambda: branch(full, k)().omega)
    _, cond_k_cold = timed(lambda: branch(cond, k)().omega)
    full_warm, cond_warm_k = best_interleaved(
        [lambda: branch(full, k)().omega, lambda: branch(cond, k)().omega], args.interleaved
    )
    bf, bk = branch(full, k)(), branch(cond, k)()
    same = float(np.max(np.abs(np.asarray(bf.omega) - np.asarray(bk.omega))))
    print(
        f"(b) full 14-DOF HBM, first {k} points: warm {full_warm:.3f} s vs condensed {cond_warm_k:.3f} s "
        f"-> condensed {full_warm / cond_warm_k:.1f}x faster (cold {full_cold:.1f} s vs {cond_k_cold:.1f} s; "
        f"the points' Ω differ by up to {same:.1e}: different step sequences)"
    )
    plain = dict(stability=False, locate=False)
    nolocate = dict(locate=False)
    branch(full, k, **plain)(), branch(cond, k, **plain)(), branch(full, k, **nolocate)(), branch(cond, k, **nolocate)()
    full_hbm, cond_hbm, full_fl, cond_fl = best_interleaved(
        [
            lambda: branch(full, k, **plain)().omega,
            lambda: branch(cond, k, **plain)().omega,
            lambda: branch(full, k, **nolocate)().omega,
            lambda: branch(cond, k, **nolocate)().omega,
        ],
        args.interleaved,
    )
    print(
        f"    with Floquet, without locating: full {full_fl:.3f} s vs condensed {cond_fl:.3f} s -> "
        f"{full_fl / cond_fl:.1f}x; harmonic balance alone: full {full_hbm:.3f} s vs condensed "
        f"{cond_hbm:.3f} s -> {full_hbm / cond_hbm:.1f}x"
    )
    cond_plain, cond_nolocate, cond_all = best_interleaved(
        [
            lambda: branch(cond, **plain)().omega,
            lambda: branch(cond, locate=False)().omega,
            lambda: branch(cond)().omega,
        ],
        args.interleaved,
    )
    print(
        f"    whole branch warm, best of {args.interleaved} interleaved: {cond_plain:.3f} s harmonic balance "
        f"alone, {cond_nolocate:.3f} s with Floquet, {cond_all:.3f} s with locating too"
    )
    warm = min(warm, cond_all)
    # The whole band 20-800 Hz: every point of both branches, with Floquet and locating (the
    # uncondensed one 20-30x slower: --band-rounds alternating runs each).
    bfull, full_band_cold = timed(lambda: branch(full)())
    nf = len(bfull)
    runs = [lambda: branch(full)().omega, lambda: branch(cond)().omega]
    full_band, cond_band = best_interleaved(runs, args.band_rounds)
    print(
        f"    whole band 20-800 Hz, Floquet and locating, best of {args.band_rounds} interleaved: "
        f"full {full_band:.2f} s ({nf} points, cold {full_band_cold:.1f} s) vs condensed {cond_band:.3f} s "
        f"({n} points) -> {full_band / cond_band:.1f}x per branch, {(full_band / nf) / (cond_band / n):.1f}x per point"
    )
    warm = min(warm, cond_band)

    d = b.to_numpy()
    pick = np.linspace(0, n - 1, args.ni_points + 2).astype(int)[1:-1]
    opts = hj.IntegrationOptions(n_transient=args.ni_transient, n_record=10)
    ni = lambda w: hj.steady_state(rotor, jnp.asarray(w), options=opts).y
    _, ni_cold = timed(lambda: ni(d["omega"][pick[0]]))
    # Each frequency's NI twice, in alternation with the branch (the same machine state for
    # both sides of the ratio): the best of the two per frequency, the mean over frequencies.
    per, again = [], []
    for i in pick:
        tries = []
        for _ in range(2):
            tries.append(timed(lambda: ni(d["omega"][i]))[1])
            again.append(timed(lambda: branch(cond)().omega)[1])
        per.append(min(tries))
    warm = min(warm, *again)
    ni_sweep = float(np.mean(per)) * n
    print(
        f"(c) NI at {[round(float(rotor.omega_to_hz(d['omega'][i])), 1) for i in pick]} Hz: "
        f"{np.mean(per):.2f} s/point warm (first {ni_cold:.1f} s) -> {n} points {ni_sweep:.0f} s"
    )
    print(f"    NI sweep / condensed branch (warm, the best of its runs: {warm:.3f} s): {ni_sweep / warm:.0f}x")
    floquet_paths(rotor, cond, b, args.dense_points)
    branch_floquet(rotor, cond, b, args.floquet_rounds)
    print("targets: condensed <= 3x pair; >= 10x faster than full; >= 1000x faster than NI")


def floquet_paths(rotor, hb, b, dense_points):
    """(d) The monodromy of every branch point by the exact piecewise-constant path (the
    default for this rotor), by the structured collocation it replaced, both at the default
    64 steps, against the dense Magnus product at 2048 steps on `dense_points` of them."""
    from hypoidjax._solvers import floquet as F

    n = len(b)
    u = jnp.concatenate([b.unknowns[:n].reshape(n, -1), b.omega[:n, None]], 1)
    shape, fz = tuple(hb.unknown_shape(rotor)), rotor.frozen()
    vm = fz.variational_model()

    def run(method, steps, pts):
        def one(p):
            c = hb.full_coeffs(fz, p[:-1].reshape(shape), p[-1])
            return jnp.abs(F.system_multipliers(fz, method(vm, hb, c, p[-1], steps))[0])

        fn = jax.jit(lambda pts: jax.lax.map(one, pts))
        jax.block_until_ready(fn(pts))
        out, dt = timed(lambda: fn(pts))
        return np.asarray(out), dt / pts.shape[0]

    exact, t_exact = run(F._piecewise_constant_monodromy, 64, u)
    coll, t_coll = run(F._structured_monodromy, 64, u)
    sub = np.linspace(0, n - 1, dense_points).astype(int)
    dense, _ = run(F._dense_monodromy, 2048, u[sub])
    print(
        f"(d) Floquet per point, 64 steps: exact piecewise-constant {1e6 * t_exact:.0f} us, structured "
        f"collocation {1e6 * t_coll:.0f} us ({t_coll / t_exact:.1f}x); max | |mu|max - dense 2048 | on "
        f"{dense_points} points: {np.max(np.abs(exact[sub] - dense)):.1e} vs {np.max(np.abs(coll[sub] - dense)):.1e}; "
        f"exact vs collocation over all {n} points: max {np.max(np.abs(exact - coll)):.1e}"
    )


def branch_floquet(rotor, hb, b, rounds):
    """(e) The branch's Floquet stage as `continuation` runs it (`branch_multipliers`: the points
    that stay in one contact state share one eigendecomposition) against a per-point monodromy
    loop, in interleaved rounds (this machine's speed drifts between runs)."""
    from hypoidjax._solvers import floquet as F
    from hypoidjax._solvers.bifurcation import point_multipliers

    n = len(b)
    u = jnp.concatenate([b.unknowns.reshape(b.unknowns.shape[0], -1), b.omega[:, None]], 1)
    shape, fz, steps = tuple(hb.unknown_shape(rotor)), rotor.frozen(), F.default_floquet_steps(hb)

    def run(u, n, shared):
        if shared:
            at = lambda k: hb.full_coeffs(fz, u[k, :-1].reshape(shape), u[k, -1])
            return F.branch_multipliers(fz, hb, at, u[:, -1], n, steps)
        one = lambda k, mu: mu.at[k].set(point_multipliers(fz, hb, u[k], shape, steps))
        return jax.lax.fori_loop(0, n, one, jnp.full((u.shape[0], F.n_multipliers(fz)), jnp.nan + 0j))

    fn = jax.jit(run, static_argnums=2)
    out = {s: np.asarray(fn(u, n, s))[:n] for s in (False, True)}
    times = {False: [], True: []}
    for _ in range(rounds):
        for s in (False, True):
            times[s].append(timed(lambda: fn(u, n, s))[1] / n)
    lo = {s: 1e6 * min(t) for s, t in times.items()}
    med = {s: 1e6 * float(np.median(t)) for s, t in times.items()}
    diff = np.max(np.abs(np.abs(out[False]) - np.abs(out[True])))
    print(
        f"(e) branch Floquet, {n} points, {rounds} interleaved rounds: per-point monodromy {lo[False]:.0f} us "
        f"(median {med[False]:.0f}), shared contact spectrum {lo[True]:.0f} us (median {med[True]:.0f}) -> "
        f"{lo[True] / lo[False]:.2f}x (median {med[True] / med[False]:.2f}x); max ||mu| difference| {diff:.1e}"
    )


if __name__ == "__main__":
    main()
