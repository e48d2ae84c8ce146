"""The structured Floquet's low-rank accumulation: the real block eigenbasis against the complex one.

`_structured_monodromy` (systems with a `structure()` whose Jacobian is not piecewise constant:
the heavy rotor with its time-varying mesh, the coupled drivelines) accumulates
``Π (D + L R)`` in the eigenbasis of the constant state matrix. Since 2026-12-22 that basis is
``X T``, the real and imaginary parts of the conjugate eigenvector pairs, where every factor
is real and ``D`` is 2x2 blocks (`floquet._LowRank`); before, it was ``X`` itself, in complex
arithmetic. This benchmark takes the library's paired step factors at a branch point, maps
them back to the complex basis (``L_c = T L``, ``R_c = R T⁻¹``, the same diagonal), accumulates
both ways and prints the monodromies' difference, the multipliers' and the time of each
accumulation in interleaved rounds (the mapping is not timed).

    python benchmarks/bench_floquet_basis.py [--system heavy-rotor|driveline] [--rounds 6]
"""

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

import hypoidjax as hj
from hypoidjax._solvers import floquet as F
from hypoidjax._solvers.condensed import CondensedHarmonicBalance
from hypoidjax._systems import driveline_presets as dp
from hypoidjax._systems.rotor_presets import table_5_1_rotor


def build(name):
    if name == "heavy-rotor":
        return table_5_1_rotor(load="heavy", bearings="ti"), 8, 20.0, 800.0
    rotor = dp.table_6_1_rotor()
    h, seats = dp.identified_housing(10)
    return dp.attach_propshaft(dp.attach_housing(rotor, h, seats), *dp.table_7_1_shaft_parts()), 6, 50.0, 500.0


def real_basis(lam):
    """``T`` with ``X T`` = [Re x_j, Im x_j] for each conjugate pair, the partner permutation
    and the sign of the imaginary coupling in ``T⁻¹ diag(d) T``."""
    n2 = lam.size
    perm = np.array([int(np.argmin(np.abs(lam - np.conj(v)))) for v in lam])
    t = np.zeros((n2, n2), complex)
    for j in range(n2):
        k = perm[j]
        if k == j:
            t[j, j] = 1.0
        elif lam[j].imag > 0:
            t[j, j], t[k, j] = 0.5, 0.5
            t[j, k], t[k, k] = -0.5j, 0.5j
    return t, perm


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--system", choices=("heavy-rotor", "driveline"), default="heavy-rotor")
    ap.add_argument("--rounds", type=int, default=6)
    ap.add_argument("--steps", type=int, default=64)
    a = ap.parse_args()
    system, r, lo, hi = build(a.system)
    hb = CondensedHarmonicBalance(r)
    fz = system.frozen()
    vm = fz.variational_model()
    b = hj.continuation(
        system,
        float(system.hz_to_omega(lo)),
        float(system.hz_to_omega(hi)),
        hb=hb,
        stability=False,
        locate=False,
        max_points=600,
    )
    i = len(b) // 2
    x, w = b.unknowns[i].reshape(tuple(hb.unknown_shape(system))), b.omega[i]
    coeffs = jax.jit(lambda x, w: hb.full_coeffs(fz, x, w))(x, w)
    spec = F._low_rank(vm)
    h = hb.period(w) / a.steps
    t0 = jnp.arange(2 * a.steps) * h / 2
    factors = jax.jit(lambda c, w: F._collocation_factors(vm, spec, hb, c, w, t0, jnp.full(2 * a.steps, h / 2)))(
        coeffs, w
    )
    paired = F._two_by_two(spec, factors)
    lam = np.asarray(spec.lam)
    t, perm = real_basis(lam)
    tj, tij = jnp.asarray(t), jnp.asarray(np.linalg.inv(t))
    d, left, right = paired
    left_c = jnp.einsum("ij,kjr->kir", tj, left.astype(complex))
    right_c = jnp.einsum("krj,ji->kri", right.astype(complex), tij)
    x_c = spec.x.astype(complex) @ tij
    x_c_inv = tj @ spec.xinv.astype(complex)

    def complex_accumulate(d, l, r):  # the accumulation before 2026-12-22
        def step(acc, f):
            d, l, r = f
            return d[:, None] * acc + l @ (r @ acc), None

        acc, _ = jax.lax.scan(step, jnp.eye(lam.size, dtype=complex), (d, l, r))
        return jnp.real(x_c @ acc @ x_c_inv)

    f_complex = jax.jit(complex_accumulate)
    f_real = jax.jit(lambda f: F._accumulate(spec, f))
    runs = ((f_complex, (d, left_c, right_c)), (f_real, (paired,)))
    mc, mr = (jax.block_until_ready(f(*args)) for f, args in runs)
    times = ([], [])
    for _ in range(a.rounds):
        for k, (f, args) in enumerate(runs):
            t1 = time.perf_counter()
            for _ in range(10):
                out = f(*args)
            jax.block_until_ready(out)
            times[k].append(1e6 * (time.perf_counter() - t1) / 10)
    mu = lambda m: F.system_multipliers(fz, m)
    mu_c, mu_r = np.asarray(mu(mc)), np.asarray(mu(mr))
    print(
        f"{a.system}: {lam.size} states, {int(np.sum(perm == np.arange(lam.size)))} real eigenvalues, rank "
        f"{left.shape[-1]} per paired step, {left.shape[0]} paired steps, point {float(system.omega_to_hz(w)):.1f} Hz"
    )
    print(
        f"  monodromy difference "
        f"{float(jnp.max(jnp.abs(mc - mr))):.1e} (scale {float(jnp.max(jnp.abs(mc))):.1f}); multipliers "
        f"(rigid modes removed) differ by {np.max(np.abs(mu_c - mu_r)):.1e}, largest |mu| {np.abs(mu_c[0]):.10f}"
    )
    tc, tr = min(times[0]), min(times[1])
    print(f"  accumulation: complex {tc:.0f} us, real blocks {tr:.0f} us -> {tr / tc:.2f}x")


if __name__ == "__main__":
    main()
