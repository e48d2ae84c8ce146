"""The coupled driveline (rotor + housing + propeller shaft) against the 14-DOF rotor and NI, in one run.

1. The condensed-HBM branch (continuation with Floquet) over a mesh-frequency band of
   (a) the 14-DOF Table 6.1 rotor and (b) the same rotor with the identified housing
   (10 modes) and the Craig-Bampton propeller shaft (12 DOF): 36 DOF. Compile and first
   solve seconds from `timed_continuation`, then the best warm solve of three (the NI below
   is timed warm too), ms per branch point, ratio (b)/(a).
2. NI on the coupled driveline at a sample of the branch's frequencies (Dopri8,
   rtol = atol = 1e-9, `--transient` + 2 recorded mesh periods from the static state): seconds
   per point, ratio to the branch's time per point and the extrapolated whole-branch ratio.

    python benchmarks/bench_driveline.py [--harmonics 6] [--ni-points 3] [--transient 200]
"""

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

import hypoidjax as hj
from hypoidjax._systems import driveline_presets as dp


def branch(system, lo_hz, hi_hz, R):
    """The branch, and its timings: the first call's (compile and solve) and the best warm solve of 3."""
    run = lambda: hj.timed_continuation(  # noqa: E731
        system,
        float(system.hz_to_omega(lo_hz)),
        float(system.hz_to_omega(hi_hz)),
        harmonics=R,
        formulation="condensed",
        max_points=600,
    )
    br, t = run()
    t["warm_s"] = min(run()[1]["solve_s"] for _ in range(3))
    return br, t


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--harmonics", type=int, default=6)
    ap.add_argument("--ni-points", type=int, default=3)
    ap.add_argument("--transient", type=int, default=200)
    ap.add_argument("--band", type=float, nargs=2, default=(50.0, 500.0))
    a = ap.parse_args()
    rotor = dp.table_6_1_rotor()
    h, seats = dp.identified_housing(10)
    full = dp.attach_propshaft(dp.attach_housing(rotor, h, seats), *dp.table_7_1_shaft_parts())
    print(f"devices: {jax.devices()}; R = {a.harmonics}; band {a.band[0]:.0f}-{a.band[1]:.0f} Hz")
    res = {}
    for name, sys_ in (("14-DOF rotor", rotor), (f"coupled driveline ({full.ndof} DOF)", full)):
        br, t = branch(sys_, *a.band, a.harmonics)
        n = len(br)
        res[name] = (br, t, n)
        print(
            f"{name:28s} points {n:4d}  ok {br.ok}  compile {t['compile_s']:7.2f} s  "
            f"first solve {t['solve_s']:6.2f} s  "
            f"warm {t['warm_s']:6.3f} s  {1e3 * t['warm_s'] / n:6.2f} ms/point"
        )
    (br_r, t_r, n_r), (br_f, t_f, n_f) = res.values()
    print(f"coupled / rotor (warm): solve {t_f['warm_s'] / t_r['warm_s']:.2f}x, per point "
          f"{(t_f['warm_s'] / n_f) / (t_r['warm_s'] / n_r):.2f}x (target < 5x)")  # fmt: skip

    omegas = np.asarray(br_f.omega)[np.linspace(0, n_f - 1, a.ni_points).astype(int)]
    run = jax.jit(
        jax.vmap(
            lambda w: (
                hj.steady_state(
                    full, w, n_transient=a.transient, n_record=2, samples_per_period=32, rtol=1e-9, atol=1e-9
                ).y_final
            )
        )
    )
    w = jnp.asarray(omegas)
    t0 = time.perf_counter()
    jax.block_until_ready(run(w))
    t_first = time.perf_counter() - t0
    t0 = time.perf_counter()
    jax.block_until_ready(run(w))
    t_one = (time.perf_counter() - t0) / len(omegas)
    sweep = t_one * n_f
    print(
        f"NI ({a.transient}+2 periods, {len(omegas)} points): first call {t_first:.2f} s, warm {t_one:.2f} s/point; "
        f"NI sweep over the {n_f} branch points ≈ {sweep:.0f} s vs the warm branch {t_f['warm_s']:.3f} s: "
        f"{sweep / t_f['warm_s']:.0f}x (target ≥ 1000x; against the first solve {sweep / t_f['solve_s']:.0f}x)"
    )


if __name__ == "__main__":
    main()
