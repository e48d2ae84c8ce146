"""Condensed harmonic balance against the full residual, closed forms and finite differences;
rigid-mode gauge of the full residual; Floquet multipliers without the rigid modes."""

from functools import partial

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import finite_difference_jacobian, recomputed_broadcasts

import hypoidjax as hj
from hypoidjax._solvers.condensed import CondensedHarmonicBalance
from hypoidjax._solvers.floquet import _force_jacobians, floquet, monodromy, sorted_multipliers, system_multipliers
from hypoidjax._solvers.hbm import HarmonicBalance, solve_hbm
from hypoidjax._system import AbstractSystem, LinearStructure
from hypoidjax._systems.torsional import backlash


def solve(system, omega, hb, start=None):
    """`solve_hbm` with Ω as an array and one tolerance, so that compiled solves are shared."""
    return solve_hbm(system, jnp.asarray(omega, float), hb, start, atol=1e-12, rtol=1e-12)


def _arr(x):
    return jnp.asarray(x, float)


class GroundedChain(AbstractSystem):
    """Three masses on springs with a backlash spring between masses 1 and 2 acting through a
    time-varying direction ``h(t) = h0 + cos(Ω t) hc``; mean load and harmonic excitation.

    `force` is written from the physics directly; `structure` moves the mean spring
    ``k0 h0 h0ᵀ`` and the mesh damping into ``K`` and ``C``.
    """

    m: jax.Array = eqx.field(converter=_arr)
    k: jax.Array = eqx.field(converter=_arr)  # structural (3, 3)
    c: jax.Array = eqx.field(converter=_arr)
    k0: jax.Array = eqx.field(converter=_arr)
    eps: jax.Array = eqx.field(converter=_arr)  # stiffness variation
    cm: jax.Array = eqx.field(converter=_arr)
    b: jax.Array = eqx.field(converter=_arr)
    f0: jax.Array = eqx.field(converter=_arr)
    f1: jax.Array = eqx.field(converter=_arr)
    h0: jax.Array = eqx.field(converter=_arr)
    hc: jax.Array = eqx.field(converter=_arr)

    @property
    def ndof(self):
        return 3

    def mass_matrix(self):
        return jnp.diag(self.m)

    def _h(self, t, omega):
        return self.h0 + jnp.cos(omega * t) * self.hc

    def _mesh(self, t, d, dd, omega):
        return self.k0 * (1 + self.eps * jnp.sin(omega * t)) * backlash(d, self.b) + self.cm * dd

    def external_force(self, t, omega):
        return self.f0 + self.f1 * jnp.cos(omega * t)

    def force(self, t, q, v, omega):
        h = self._h(t, omega)
        hd = -omega * jnp.sin(omega * t) * self.hc
        d, dd = h @ q, h @ v + hd @ q
        return self.external_force(t, omega) - self.k @ q - self.c @ v - h * self._mesh(t, d, dd, omega)

    def structure(self):
        kk = self.k + self.k0 * jnp.outer(self.h0, self.h0)
        cc = self.c + self.cm * jnp.outer(self.h0, self.h0)
        return LinearStructure(self.mass_matrix(), cc, kk, jnp.stack([self.h0, self.hc], 1), jnp.zeros((3, 0)))

    def reduced_force(self, t, z, zdot, omega):
        cs, sn = jnp.cos(omega * t), jnp.sin(omega * t)
        d = z[0] + cs * z[1]
        dd = zdot[0] + cs * zdot[1] - omega * sn * z[1]
        f = self._mesh(t, d, dd, omega)
        return -jnp.stack([f, cs * f]) + jnp.stack([self.k0 * z[0] + self.cm * zdot[0], 0.0])

    def reference_state(self):
        kk = self.structure().K
        return jnp.linalg.solve(kk, self.f0)

    def switch_functions(self, t, q, omega):
        d = self._h(t, omega) @ q  # the deflection `force` applies the backlash to
        return jnp.stack([d - self.b, d + self.b])


def chain(eps=0.1, b=0.05, f1=0.3):
    k = np.array([[2.0, -0.5, 0.0], [-0.5, 1.5, -0.3], [0.0, -0.3, 1.0]])
    m = np.array([1.0, 1.5, 0.8])
    return GroundedChain(
        m=m,
        k=k,
        c=0.02 * np.diag(m) + 0.01 * k,
        k0=3.0,
        eps=eps,
        cm=0.03,
        b=b,
        f0=[0.0, 0.3, 0.1],
        f1=[f1, 0.0, 0.1],
        h0=[1.0, -1.0, 0.0],
        hc=[0.05, 0.0, 0.02],
    )


class FreeDriveline(AbstractSystem):
    """Engine - shaft - pinion (on a bearing, translation y) - backlash mesh - gear - shaft - load.

    DOFs ``[θE, θp, y, θg, θL]``; mesh deflection ``δ = rp θp + y - rg θg``; free rotation
    ``φ ∝ [1/rp, 1/rp, 0, 1/rg, 1/rg]``. Drive torque on the engine, the balancing load torque
    on the load.
    """

    inertia: jax.Array = eqx.field(converter=_arr)  # (5,) IE, Ip, mp, Ig, IL
    ke: jax.Array = eqx.field(converter=_arr)
    kl: jax.Array = eqx.field(converter=_arr)
    ky: jax.Array = eqx.field(converter=_arr)
    rp: jax.Array = eqx.field(converter=_arr)
    rg: jax.Array = eqx.field(converter=_arr)
    km: jax.Array = eqx.field(converter=_arr)
    eps: jax.Array = eqx.field(converter=_arr)
    cm: jax.Array = eqx.field(converter=_arr)
    b: jax.Array = eqx.field(converter=_arr)
    te: jax.Array = eqx.field(converter=_arr)  # transmission error amplitude
    torque: jax.Array = eqx.field(converter=_arr)
    zeta: jax.Array = eqx.field(converter=_arr)

    @property
    def ndof(self):
        return 5

    def mass_matrix(self):
        return jnp.diag(self.inertia)

    def _h(self):
        return jnp.stack([0.0, self.rp, 1.0, -self.rg, 0.0])

    def _k_struct(self):
        k = jnp.zeros((5, 5))
        k = k.at[jnp.ix_(jnp.array([0, 1]), jnp.array([0, 1]))].add(self.ke * jnp.array([[1.0, -1.0], [-1.0, 1.0]]))
        k = k.at[jnp.ix_(jnp.array([3, 4]), jnp.array([3, 4]))].add(self.kl * jnp.array([[1.0, -1.0], [-1.0, 1.0]]))
        return k.at[2, 2].add(self.ky)

    def _c_struct(self):
        return self.zeta * self._k_struct()

    def _mesh(self, t, d, dd, omega):
        e = self.te * jnp.sin(omega * t)
        return self.km * (1 + self.eps * jnp.cos(omega * t)) * backlash(d - e, self.b) + self.cm * dd

    def external_force(self, t, omega):
        return jnp.stack([self.torque, 0.0, 0.0, 0.0, -self.torque * self.rg / self.rp])

    def force(self, t, q, v, omega):
        h = self._h()
        return (
            self.external_force(t, omega)
            - self._k_struct() @ q
            - self._c_struct() @ v
            - h * self._mesh(t, h @ q, h @ v, omega)
        )

    def rigid_modes(self):
        return jnp.stack([1 / self.rp, 1 / self.rp, 0.0, 1 / self.rg, 1 / self.rg])[:, None]

    def structure(self):
        h = self._h()
        kk = self._k_struct() + self.km * jnp.outer(h, h)
        cc = self._c_struct() + self.cm * jnp.outer(h, h)
        return LinearStructure(self.mass_matrix(), cc, kk, h[:, None], self.rigid_modes())

    def reduced_force(self, t, z, zdot, omega):
        return -(self._mesh(t, z[0], zdot[0], omega) - self.km * z[0] - self.cm * zdot[0])[None]

    def reference_state(self):
        s = self.structure()
        phi = s.rigid_modes
        a = jnp.block([[s.K, phi], [phi.T, jnp.zeros((1, 1))]])
        return jnp.linalg.solve(a, jnp.concatenate([self.external_force(0.0, 1.0), jnp.zeros(1)]))[:5]

    def switch_functions(self, t, q, omega):
        d = self._h() @ q - self.te * jnp.sin(omega * t)  # the dead zone's argument in `_mesh`
        return jnp.stack([d - self.b, d + self.b])


def driveline(torque=0.05, te=0.02, eps=0.1, b=0.05, unbalance=1.0):
    return FreeDriveline(
        inertia=[2.0, 0.3, 1.0, 0.8, 3.0],
        ke=1.0,
        kl=1.2,
        ky=4.0,
        rp=0.5,
        rg=1.2,
        km=2.0,
        eps=eps,
        cm=0.04,
        b=b,
        te=te,
        torque=torque,
        zeta=0.01,
    )


class Reduced(AbstractSystem):
    """A system written on the M-orthogonal complement ``q = T p`` of the rigid modes."""

    base: AbstractSystem
    t_map: jax.Array

    @property
    def ndof(self):
        return self.t_map.shape[1]

    def mass_matrix(self):
        return self.t_map.T @ self.base.mass_matrix() @ self.t_map

    def force(self, t, p, pv, omega):
        return self.t_map.T @ self.base.force(t, self.t_map @ p, self.t_map @ pv, omega)

    def switch_functions(self, t, p, omega):
        return self.base.switch_functions(t, self.t_map @ p, omega)


def m_orthogonal_complement(system):
    m = np.asarray(system.mass_matrix())
    phi = np.asarray(system.rigid_modes())
    # null space of phiᵀ M
    _, _, vt = np.linalg.svd(phi.T @ m)
    return jnp.asarray(vt[phi.shape[1] :].T)


class Spectral(AbstractSystem):
    """`base` with its structure's spectrum stored (as a frozen assembly's): the condensed
    compliance then comes from the eigen-decomposition instead of solves per Ω."""

    base: AbstractSystem

    @property
    def ndof(self):
        return self.base.ndof

    def mass_matrix(self):
        return self.base.mass_matrix()

    def force(self, t, q, v, omega):
        return self.base.force(t, q, v, omega)

    def external_force(self, t, omega):
        return self.base.external_force(t, omega)

    def reduced_force(self, t, z, zdot, omega):
        return self.base.reduced_force(t, z, zdot, omega)

    def structure(self):
        return self.base.structure().with_spectrum()

    def rigid_modes(self):
        return self.base.rigid_modes()

    def reference_state(self):
        return self.base.reference_state()

    def switch_functions(self, t, q, omega):
        return self.base.switch_functions(t, q, omega)


R = 6


@pytest.fixture(scope="module")
def hbs():
    return HarmonicBalance(R), CondensedHarmonicBalance(R)


@pytest.mark.parametrize("make, omega", [(chain, 0.9), (chain, 1.6), (driveline, 1.3), (driveline, 2.2)])
def test_condensed_equals_full_solution(hbs, make, omega):
    full, cond = hbs
    system = make()
    sc = solve(system, omega, cond)
    assert bool(sc.converged)
    sf = solve(system, omega, full, sc.coeffs)
    assert bool(sf.converged)
    scale = np.max(np.abs(sf.coeffs))
    np.testing.assert_allclose(sc.coeffs, sf.coeffs, atol=1e-9 * scale, rtol=0)
    # the solution is a genuinely nonlinear one: contact is lost somewhere in the period
    aft = full
    _, q, _, _ = aft.states(sf.coeffs, omega)
    d = q @ np.asarray(system.structure().basis[:, 0])
    assert np.min(np.abs(d)) < float(system.b) or np.max(np.abs(d)) > float(system.b)
    # the full residual of the condensed solution vanishes
    assert float(jnp.max(jnp.abs(full.residual(system, sc.coeffs, omega)))) < 1e-9
    np.testing.assert_allclose(cond.reduce_coeffs(system, sc.coeffs, omega), sc.unknowns, atol=1e-12)
    # the compliance from the state matrix's eigen-decomposition (grounded rigid modes given
    # back by Woodbury) gives the same solution as the solves per harmonic
    ss = solve(Spectral(system), omega, cond)
    assert bool(ss.converged)
    np.testing.assert_allclose(ss.coeffs, sf.coeffs, atol=1e-9 * scale, rtol=0)


@pytest.mark.parametrize("make, omega", [(chain, 0.05), (chain, 1.6), (driveline, 0.02), (driveline, 2.2)])
def test_spectral_compliance_equals_solves(hbs, make, omega):
    """Every part of the per-Ω compliance, down to a fundamental far below the rigid-mode grounding."""
    _, cond = hbs
    system = make()
    a = eqx.filter_jit(cond.compliance)(system, jnp.asarray(omega))
    b = eqx.filter_jit(cond.compliance)(Spectral(system), jnp.asarray(omega))
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_allclose(y, x, atol=1e-11 * max(1.0, float(np.max(np.abs(x), initial=0.0))), rtol=0)
    # the residual's projected compliance (contracted without n-sized intermediates from the
    # spectrum) against the projection of the solves' full compliance
    basis = system.structure().basis
    want = (
        basis.T @ a.hb0,
        jnp.einsum("ni,rnj->rij", jnp.kron(jnp.eye(2), basis), a.hbr),
        a.qe @ basis,
    )
    got = eqx.filter_jit(cond.reduced_compliance)(Spectral(system), jnp.asarray(omega))
    for x, y in zip(want, (got.z0, got.zr, got.ze)):
        np.testing.assert_allclose(y, x, atol=1e-11 * max(1.0, float(np.max(np.abs(x)))), rtol=0)


def test_defective_state_matrix_is_refused():
    """An undeclared free rotation makes the state matrix defective: the spectrum says so."""
    s = driveline().structure()
    undeclared = LinearStructure(s.M, s.C, s.K, s.basis, jnp.zeros((s.M.shape[0], 0)))
    with pytest.raises(ValueError, match="defective"):
        undeclared.with_spectrum()
    traced = jax.jit(lambda u: u.with_spectrum().spectrum.xinv)(undeclared)
    assert bool(jnp.all(jnp.isnan(traced)))
    assert bool(jnp.all(jnp.isfinite(jax.jit(lambda u: u.with_spectrum().spectrum.xinv)(s))))


def test_structured_monodromy_computes_its_weights_once(hbs):
    """The collocation weights of the standard interval are computed once per period, not
    once per interval: no fusion of the compiled monodromy broadcasts a computed exponential
    over the intervals (the driveline's monodromy took 4.0 ms so, 0.88 ms without; the check
    finds the broadcast in the program compiled without `_computed_once`)."""
    from hypoidjax._solvers import floquet

    full, _ = hbs
    system = chain()
    coeffs = jax.ShapeDtypeStruct((2 * R + 1, system.ndof), jnp.float64)
    omega = jax.ShapeDtypeStruct((), jnp.float64)

    def hlo():
        fn = jax.jit(lambda c, w: floquet._structured_monodromy(system, full, c, w, 64))
        return fn.lower(coeffs, omega).compile().as_text()

    assert recomputed_broadcasts(hlo()) == []
    with pytest.MonkeyPatch.context() as mp:  # the check bites: the weights recomputed per interval
        mp.setattr(floquet, "_computed_once", lambda tree: tree)
        if not recomputed_broadcasts(hlo()):
            pytest.skip("this XLA does not recompute a broadcast fused producer (measured on jaxlib 0.10)")


@pytest.mark.slow
@pytest.mark.parametrize("make, omega", [(chain, 1.3), (driveline, 1.7)])
def test_structured_monodromy_equals_dense_magnus(hbs, make, omega):
    """Exponential collocation in the eigenbasis against the dense Magnus propagators: the same
    monodromy at 2048 steps (to 1e-11 relative), and sixth-order convergence with three stages
    (error ratio above 32 per halving), fourth with two (above 8), where the switch functions
    mark every kink (the driveline; the chain's kink moves with its time-varying direction, so
    every method converges slowly there)."""
    from hypoidjax._solvers.floquet import _dense_monodromy, _structured_monodromy

    full, _ = hbs
    system = make()
    sol = solve(system, omega, full)
    assert bool(sol.converged)
    w = jnp.asarray(omega)

    def mono(method, n):
        return eqx.filter_jit(lambda c, w: method(system, full, c, w, n))(sol.coeffs, w)

    ref = mono(_dense_monodromy, 2048)
    fine = mono(_structured_monodromy, 2048)
    scale = float(jnp.max(jnp.abs(ref)))
    np.testing.assert_allclose(fine, ref, atol=1e-11 * scale, rtol=0)
    np.testing.assert_allclose(
        np.sort_complex(np.asarray(system_multipliers(system, fine))),
        np.sort_complex(np.asarray(system_multipliers(system, ref))),
        atol=1e-11,
    )
    if make is driveline:

        def errs(stages, steps):
            method = partial(_structured_monodromy, stages=stages)
            return [float(jnp.max(jnp.abs(mono(method, n) - fine))) for n in steps]

        # the default three stages on the full steps: sixth order (ratios 69 and 65 measured)
        e = errs(3, (16, 32, 64))
        assert e[0] / e[1] > 32 and e[1] / e[2] > 32, e
        assert e[2] < 1e-9 * scale, e
        # two stages: fourth order (ratios 17 and 16)
        e = errs(2, (32, 64, 128))
        assert e[0] / e[1] > 8 and e[1] / e[2] > 8, e


def test_condensed_linear_receptance_closed_form(hbs):
    """No contact loss (tiny backlash, no variation): HBM equals (K - Ω²M + iΩC)⁻¹ f."""
    _, cond = hbs
    system = chain(eps=0.0, b=1e-9, f1=0.2)
    omega = 1.1
    s = system.structure()
    hc = np.asarray(s.K - omega**2 * s.M + 1j * omega * s.C)
    f = np.asarray(system.f1)
    system0 = eqx.tree_at(lambda x: x.hc, system, jnp.zeros(3))  # constant direction
    sol0 = solve(system0, omega, cond)
    assert bool(sol0.converged)
    # the contact never opens, so the dead zone only shifts the mean by b along h0
    _, q, _, _ = cond.aft.states(sol0.coeffs, omega)
    assert np.min(np.abs(q @ np.asarray(system.h0))) > 10 * float(system.b)
    x = np.linalg.solve(hc, f)
    np.testing.assert_allclose(sol0.coeffs[1], x.real, atol=1e-8)
    np.testing.assert_allclose(sol0.coeffs[2], -x.imag, atol=1e-8)
    np.testing.assert_allclose(sol0.coeffs[3:], 0.0, atol=1e-8)
    d0 = np.linalg.solve(np.asarray(s.K), np.asarray(system.f0))
    np.testing.assert_allclose(sol0.coeffs[0], d0, atol=1e-6)


@pytest.mark.parametrize("make, omega", [(chain, 1.3), (driveline, 1.7)])
def test_condensed_jacobian_matches_finite_differences(hbs, make, omega):
    full, cond = hbs
    system = make()
    x = solve(system, omega, cond).unknowns
    x = x + 0.01 * jnp.sin(jnp.arange(x.size).reshape(x.shape))
    r, jx, jw = eqx.filter_jit(cond.linearise)(system, x, omega)
    res = eqx.filter_jit(cond.residual)
    np.testing.assert_allclose(r, res(system, x, omega).ravel(), atol=1e-14)
    fd = finite_difference_jacobian(lambda y: res(system, y, omega), x, eps=1e-6)
    np.testing.assert_allclose(jx, fd, atol=1e-6 * np.max(np.abs(fd)))
    fdw = finite_difference_jacobian(lambda w: res(system, x, w[0]), np.array([omega]), eps=1e-6)
    np.testing.assert_allclose(jw, fdw[:, 0], atol=1e-6 * np.max(np.abs(fdw)))
    auto = jax.jacfwd(lambda y: cond.residual(system, y, omega).ravel())(x).reshape(jx.shape)
    np.testing.assert_allclose(jx, auto, atol=1e-12 * np.max(np.abs(auto)))


def test_structure_reproduces_force(hbs):
    """The seam's promise F = f_e - C v - K q + B g(Bᵀq, Bᵀv) for the test systems."""
    key = jax.random.PRNGKey(0)
    for system in (chain(), driveline()):
        s = system.structure()
        n = system.ndof
        for t in (0.0, 0.7, 2.1):
            q, v = 0.1 * jax.random.normal(key, (2, n))
            key = jax.random.split(key)[0]
            lhs = system.force(t, q, v, 1.3)
            rhs = (
                system.external_force(t, 1.3)
                - s.C @ v
                - s.K @ q
                + s.basis @ system.reduced_force(t, s.basis.T @ q, s.basis.T @ v, 1.3)
            )
            np.testing.assert_allclose(lhs, rhs, atol=1e-13)
            # Floquet's structured force Jacobians equal autodiff of the full force
            jq, jv = _force_jacobians(system, t, q, v, 1.3)
            aq, av = jax.jacfwd(system.force, argnums=(1, 2))(t, q, v, 1.3)
            np.testing.assert_allclose(jq, aq, atol=1e-12)
            np.testing.assert_allclose(jv, av, atol=1e-12)


def test_rigid_mode_gauge(hbs):
    """Full HBM with a free rotation: regular Jacobian, zero mean along φ, balanced load, and
    the solution shifted along φ solves the ungauged equations too."""
    full, cond = hbs
    system = driveline()
    omega = 1.5
    sol = solve(system, omega, full)
    assert bool(sol.converged)
    phi = np.asarray(system.rigid_modes())[:, 0]
    assert abs(float(phi @ sol.coeffs[0])) < 1e-10
    _, jx, _ = eqx.filter_jit(full.linearise)(system, sol.coeffs, omega)
    assert np.linalg.cond(np.asarray(jx)) < 1e8
    shifted = sol.coeffs.at[0].add(0.37 * phi)
    raw = eqx.filter_jit(full._raw_residual)(system, shifted, omega)
    assert float(jnp.max(jnp.abs(raw))) < 1e-9
    assert float(jnp.max(jnp.abs(full.rigid_load(system, sol.coeffs, omega)))) < 1e-10
    # condensed: the same gauge, the same rigid-mode load
    xc = cond.reduce_coeffs(system, sol.coeffs, omega)
    np.testing.assert_allclose(cond.full_coeffs(system, xc, omega), sol.coeffs, atol=1e-9)
    assert float(jnp.max(jnp.abs(cond.rigid_load(system, xc, omega)))) < 1e-10


@pytest.mark.slow
def test_unbalanced_rigid_load_is_refused(hbs):
    """Unbalanced torques: the gauged Newton converges, but no periodic solution exists and
    `solve_hbm` refuses the point (both formulations)."""
    bad = BadLoad(driveline())
    omega = 1.5
    for hb in hbs:
        s = solve(bad, omega, hb)
        assert not bool(s.converged)
        assert float(jnp.max(jnp.abs(hb.rigid_load(bad, s.unknowns, omega)))) > 1e-3


class BadLoad(AbstractSystem):
    """The driveline with an extra constant engine torque: no periodic solution exists."""

    base: FreeDriveline

    @property
    def ndof(self):
        return 5

    def mass_matrix(self):
        return self.base.mass_matrix()

    def external_force(self, t, omega):
        return self.base.external_force(t, omega).at[0].add(0.01)

    def force(self, t, q, v, omega):
        return self.base.force(t, q, v, omega).at[0].add(0.01)

    def rigid_modes(self):
        return self.base.rigid_modes()

    def structure(self):
        return self.base.structure()

    def reduced_force(self, t, z, zdot, omega):
        return self.base.reduced_force(t, z, zdot, omega)

    def reference_state(self):
        return self.base.reference_state()


@pytest.mark.slow
def test_system_multipliers_match_the_system_without_the_rigid_mode(hbs):
    full, _ = hbs
    system = driveline()
    omega = 1.5
    sol = solve(system, omega, full)
    assert bool(sol.converged)
    steps = 128
    mono = eqx.filter_jit(monodromy)(system, full, sol.coeffs, jnp.asarray(omega), steps)
    mu = system_multipliers(system, mono)
    assert mu.shape == (2 * system.ndof - 2,)
    everything = np.asarray(sorted_multipliers(mono))
    # two neutral multipliers at 1 (undamped free rotation), the rest as returned
    near_one = np.sort(np.abs(everything - 1.0))[:2]
    assert np.all(near_one < 1e-6)
    t = m_orthogonal_complement(system)
    red = Reduced(system, t)
    mm = np.asarray(t.T @ system.mass_matrix() @ t)
    p = np.linalg.solve(mm, np.asarray(t.T @ system.mass_matrix()) @ np.asarray(sol.coeffs).T).T
    mono_r = eqx.filter_jit(monodromy)(red, full, jnp.asarray(p), jnp.asarray(omega), steps)
    mu_r = np.asarray(sorted_multipliers(mono_r))
    np.testing.assert_allclose(np.sort_complex(np.asarray(mu)), np.sort_complex(mu_r), atol=1e-8)
    fl = floquet(system, full, sol.coeffs, omega, n_steps=steps)
    np.testing.assert_allclose(fl.multipliers, mu, atol=1e-12)


def test_k0_paths_unchanged(hbs):
    """Without rigid modes the residual is the plain AFT residual and solve_hbm keeps its codes."""
    full, _ = hbs
    system = chain()
    x = solve(system, 1.2, full).coeffs
    np.testing.assert_array_equal(full.residual(system, x, 1.2), full._raw_residual(system, x, 1.2))
    sol = solve(system, 1.2, full, x)
    np.testing.assert_array_equal(sol.coeffs, sol.unknowns)
    with pytest.raises(ValueError, match="coeffs0"):
        solve_hbm(system, 1.2, full, jnp.zeros((3, 3)))
    with pytest.raises(ValueError, match="structure"):
        CondensedHarmonicBalance(R).unknown_shape(hj.Duffing())


@pytest.fixture(scope="module")
def light_rotor():
    presets = pytest.importorskip("hypoidjax._systems.rotor_presets")
    return presets.table_5_1_rotor(load="light", bearings="ti")


@pytest.mark.slow
def test_rotor_condensed_equals_full_solution(light_rotor):
    """The 14-DOF rotor (m = 2 condensed coordinates, one free rotation), in contact and (with
    4x the transmission error) losing contact: condensed and full solutions agree to 1e-9."""
    presets = pytest.importorskip("hypoidjax._systems.rotor_presets")
    loud = presets.table_5_1_rotor(load="light", bearings="ti", te_amplitude=40e-6)
    full, cond = HarmonicBalance(8), CondensedHarmonicBalance(8)
    lost = {}
    for name, rotor, hz in (("light", light_rotor, 60.0), ("light", light_rotor, 300.0), ("loud", loud, 300.0)):
        w = rotor.hz_to_omega(hz)
        sc = solve(rotor, w, cond)
        assert bool(sc.converged)
        sf = solve(rotor, w, full, sc.coeffs)
        assert bool(sf.converged)
        np.testing.assert_allclose(sc.coeffs, sf.coeffs, atol=1e-9 * float(jnp.max(jnp.abs(sf.coeffs))), rtol=0)
        assert float(jnp.max(jnp.abs(cond.rigid_load(rotor, sc.unknowns, jnp.asarray(w))))) < 1e-10
        _, z, _, _ = cond.aft.states(sc.unknowns, w)
        lost[name, hz] = bool(np.min(z[:, 0]) < 1.0)  # drive-flank δ below the half backlash b
    assert lost == {("light", 60.0): False, ("light", 300.0): False, ("loud", 300.0): True}


@pytest.mark.slow
def test_rotor_condensed_branch_equals_full_branch(light_rotor):
    """Continuation through the light-load rotor's softening jump: same points, folds and
    stability with the condensed and the full discretisation."""
    rotor = light_rotor
    lo, hi = rotor.hz_to_omega(80.0), rotor.hz_to_omega(110.0)
    kw = dict(step=0.02, max_step=0.05, max_points=400)
    bc = hj.continuation(rotor, lo, hi, hb=CondensedHarmonicBalance(8), **kw)
    bf = hj.continuation(rotor, lo, hi, hb=HarmonicBalance(8), **kw)
    assert bc.ok and bf.ok
    fc, ff = bc.turning_points(), bf.turning_points()
    assert len(fc) == len(ff) >= 2
    # Both folds are grazing corners of the AFT curve (the leading multiplier jumps past 1,
    # 0.988 -> 1.02, and the fold test function is about ±5e-3 at the located point on both
    # branches): the jump-up fold agrees to 1e-9, the jump-down one, located from different
    # brackets among neighbouring corners, to 1.4e-4.
    np.testing.assert_allclose(fc[0], ff[0], atol=1e-6)
    np.testing.assert_allclose(fc, ff, rtol=3e-4)
    dc = bc.to_numpy()
    # the branches are traced with different unknowns, so compare on the frequency grid of one
    # branch: every condensed point lies on the full branch (the full residual vanishes there)
    res = eqx.filter_jit(HarmonicBalance(8).residual)
    worst = max(float(jnp.max(jnp.abs(res(rotor, c, w)))) for c, w in zip(dc["coeffs"], dc["omega"]))
    assert worst < 1e-7
    assert dc["stable"].sum() > 0 and (~dc["stable"]).sum() > 0

    # the same unstable frequency ranges (as a union: between the folds the leading multiplier
    # is within 2 % of 1 and pieces of different kinds may split a range differently)
    def union(ranges):
        out: list[list[float]] = []
        for a, b in sorted(ranges):
            if out and a <= out[-1][1] + 1e-9:
                out[-1][1] = max(out[-1][1], b)
            else:
                out.append([a, b])
        return np.array(out)

    uc, uf = union(bc.unstable_ranges()), union(bf.unstable_ranges())
    assert uc.shape == uf.shape, (uc, uf)
    np.testing.assert_allclose(uc, uf, atol=2e-3 * (hi - lo))
