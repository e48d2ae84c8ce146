"""Housing and propeller shaft as driveline components (chapters 6-7).

Coupling against the independent `couple_direct` / modal transform of eqs 6.24-6.26, limits
against the bare rotor, the universal joint against eqs 7.15-7.16 written in the package frame,
harmonic balance against time integration (period-1 and period-5 with the 6/5 external
excitation) and Floquet against the finite-difference flow monodromy.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import matched_distance

import hypoidjax as hj
from hypoidjax._components.housing import couple_direct, table_6_2_matrices
from hypoidjax._components.housing_component import (
    HousingComponent,
    HousingExcitation,
    HousingMount,
    housing_acceleration_harmonics,
    housing_accelerations,
    modal_substructure,
)
from hypoidjax._components.propshaft import UniversalJoint
from hypoidjax._components.propshaft_component import JointComponent
from hypoidjax._solvers.condensed import CondensedHarmonicBalance
from hypoidjax._solvers.floquet import floquet, system_multipliers
from hypoidjax._solvers.hbm import HarmonicBalance, solve_hbm
from hypoidjax._systems import driveline_presets as dp


NON_SPIN = [0, 1, 2, 3, 4]


@pytest.fixture(scope="module")
def rotor():
    return dp.table_6_1_rotor()


@pytest.fixture(scope="module")
def full(rotor):
    h, seats = dp.table_6_2_housing()
    return dp.attach_housing(rotor, h, seats)


@pytest.fixture(scope="module")
def all_modes(rotor):
    h, seats = dp.table_6_2_housing(10)
    return dp.attach_housing(rotor, h, seats)


def _without_supports(asm, which):
    """SI matrix of `asm` with the pinion and gear supports taken out (ground → nothing)."""
    out = np.array(asm.assembled(which))
    for name in ("pinion_support", "gear_support"):
        i = asm.component_names.index(name)
        idx = np.asarray(asm.dof_maps[i])
        mat = {"stiffness": asm.components[i].matrix, "damping": asm.components[i].damping_matrix}[which]
        out[np.ix_(idx, idx)] -= np.asarray(mat)
    return out


def test_full_coupling_is_the_direct_assembly_of_table_6_2(rotor, full):
    """Eq 6.24 by `couple_direct`: the bearing springs now join body and housing coordinates."""
    m1 = np.asarray(rotor.assembled("mass"))
    c1, k1 = _without_supports(rotor, "damping"), _without_supports(rotor, "stiffness")
    sup = {n: rotor.component(n) for n in ("pinion_support", "gear_support")}
    z = np.zeros((5, 5))
    k_link = np.block([[sup["pinion_support"].matrix[:5, :5], z], [z, sup["gear_support"].matrix[:5, :5]]])
    c_link = np.block(
        [[sup["pinion_support"].damping_matrix[:5, :5], z], [z, sup["gear_support"].damping_matrix[:5, :5]]]
    )
    dofs1 = [1 + d for d in NON_SPIN] + [7 + d for d in NON_SPIN]
    ref = couple_direct((m1, c1, k1), table_6_2_matrices(), dofs1, range(10), k_link, c_link)
    for which, r in zip(("mass", "damping", "stiffness"), ref):
        got = np.asarray(full.assembled(which))
        np.testing.assert_allclose(got, np.asarray(r), rtol=0, atol=1e-12 * np.abs(r).max())
    assert full.ndof == 24 and full.n_rigid == 1


def test_partial_coupling_is_the_modal_transform_of_full(rotor, full, all_modes):
    """Eq 6.26: with x₂ = Φ q the partial model is Tᵀ (full) T, T = blockdiag(I, Φ)."""
    sub = modal_substructure(*table_6_2_matrices())
    t = np.block([[np.eye(14), np.zeros((14, 10))], [np.zeros((10, 14)), np.asarray(sub.shapes)]])
    for which in ("mass", "damping", "stiffness"):
        a = t.T @ np.asarray(full.assembled(which)) @ t
        np.testing.assert_allclose(np.asarray(all_modes.assembled(which)), a, rtol=0, atol=1e-10 * np.abs(a).max())
    # the modal model is the physical one: Table 6.2's ζ = C_i/(2 sqrt(K_i)) = 5 % on every mode
    np.testing.assert_allclose(sub.zeta, 0.05, rtol=1e-12)
    np.testing.assert_allclose(sub.omega, 1500.0 * np.arange(1, 11), rtol=1e-12)


def _mesh_force(system, hb, coeffs, omega):
    t, q, v, _ = hb.states(coeffs, omega)
    return jax.vmap(lambda ti, qi, vi: system.observables(ti, qi, vi, omega)["mesh_force"])(t, q, v)


@pytest.mark.slow
def test_partial_with_all_modes_equals_full_coupling_hbm(full, all_modes):
    """The nonlinear HBM solutions of the two couplings agree to 1e-9 (mesh force, housing)."""
    R = 4
    cond, aft = CondensedHarmonicBalance(R), HarmonicBalance(R)
    out = []
    for sys_ in (full, all_modes):
        w = sys_.hz_to_omega(140.0)
        sol = solve_hbm(sys_, w, cond, atol=1e-12, rtol=1e-12)
        assert bool(sol.converged)
        fm = _mesh_force(sys_, aft, sol.coeffs, w)
        acc = housing_acceleration_harmonics(sys_, sol.coeffs, aft.fundamental(w))
        out.append((np.asarray(fm), np.asarray(acc)))
    (f1, a1), (f2, a2) = out
    np.testing.assert_allclose(f2, f1, rtol=0, atol=1e-9 * np.abs(f1).max())
    np.testing.assert_allclose(a2, a1, rtol=0, atol=1e-9 * np.abs(a1).max())
    assert np.std(f1) > 1.0  # a genuine dynamic mesh force (N)


def mesh_receptance(system, hz):
    """``Bᵀ (K - ω²M + iωC)⁻¹ B`` of the linear structure at mesh frequencies `hz` (internal units)."""
    s = system.structure()
    out = []
    for f in np.atleast_1d(hz):
        w = float(system.hz_to_omega(f))
        d = np.asarray(s.K) - w**2 * np.asarray(s.M) + 1j * w * np.asarray(s.C)
        b = np.asarray(s.basis)
        out.append(b.T @ np.linalg.solve(d, b))
    return np.array(out)


FREQS = np.linspace(20.0, 1000.0, 25)


def test_stiff_housing_is_the_bare_rotor(rotor):
    """Housing stiffness × 1e6: the mesh sees the rigidly supported rotor; nominal: it does not."""
    h, seats = dp.table_6_2_housing()
    stiff = HousingComponent.physical(h.M, h.C, 1e6 * h.K, output_names=h.output_names)
    bare = mesh_receptance(rotor, FREQS)
    hs = mesh_receptance(dp.attach_housing(rotor, stiff, seats), FREQS)
    np.testing.assert_allclose(hs, bare, rtol=0, atol=2e-4 * np.abs(bare).max())
    nominal = mesh_receptance(dp.attach_housing(rotor, h, seats), FREQS)
    assert np.abs(nominal - bare).max() > 0.1 * np.abs(bare).max()


def test_detached_propshaft_is_the_bare_rotor(rotor):
    """Joint springs and dampers → 0: the rigid-shaft (bare) rotor; nominal joint: it changes."""
    shaft, joint = dp.table_7_1_shaft_parts(stiffness=1e-3, damping=1e-6)
    loose = dp.attach_propshaft(rotor, shaft, joint)
    bare = mesh_receptance(rotor, FREQS)
    np.testing.assert_allclose(mesh_receptance(loose, FREQS), bare, rtol=0, atol=1e-6 * np.abs(bare).max())
    shaft, joint = dp.table_7_1_shaft_parts()
    coupled = mesh_receptance(dp.attach_propshaft(rotor, shaft, joint), FREQS)
    rel = np.abs(coupled - bare).max(axis=(1, 2)) / np.abs(bare).max(axis=(1, 2))
    assert rel.max() > 0.01


def test_joint_matrices_follow_eqs_7_15_7_16_in_the_package_frame():
    """Potential of the two joint springs written directly in the package frame (spin z, shaft
    along +z): the joint point moves by (x + L θy, y - L θx); the shaft frame has y_s = -y."""
    kx, kz, cx, cz, L = 3e6, 5e6, 40.0, 70.0, 0.12
    comp = JointComponent(UniversalJoint(kx, kz, cx, cz, L))

    def energy(q, k1, k2):
        ux, uy, x, y, z, tx, ty, tz = q
        return 0.5 * k1 * (ux - (x + L * ty)) ** 2 + 0.5 * k2 * (-uy - (y - L * tx)) ** 2

    q0 = jnp.zeros(8)
    np.testing.assert_allclose(comp.stiffness(), jax.hessian(energy)(q0, kx, kz), atol=1e-6)
    np.testing.assert_allclose(comp.damping(), jax.hessian(energy)(q0, cx, cz), atol=1e-12)
    # a pinion tilt θx with the shaft held moves the joint point by -L θx along y: the spring
    # pulls the pinion back along +y with F_y = kz L θx and a moment r_J × F = -L F_y about x
    q = jnp.zeros(8).at[5].set(1e-4)
    f = -comp.stiffness() @ q
    fy = float(f[3])
    np.testing.assert_allclose(fy, kz * L * 1e-4, rtol=1e-12)
    np.testing.assert_allclose(float(f[5]), -L * fy, rtol=1e-12)
    obs = comp.observables(0.0, q, jnp.zeros(8), 1.0)
    np.testing.assert_allclose(obs["joint_force_y"], fy, rtol=1e-12)


def test_mount_reactions_use_the_relative_displacement(rotor):
    """A rigid translation of body and seat together loads no bearing beyond its operating point."""
    sup = rotor.component("pinion_support")
    mount = HousingMount(sup, np.eye(6)[:, :5])
    q = jnp.concatenate([jnp.array([1e-5, -2e-5, 3e-6, 1e-5, 2e-5, 0.4]), jnp.array([1e-5, -2e-5, 3e-6, 1e-5, 2e-5])])
    got = mount.observables(0.0, q, 0 * q, 1.0)
    ref = sup.observables(0.0, jnp.zeros(6), jnp.zeros(6), 1.0)
    for k in ref:
        np.testing.assert_allclose(got[k], ref[k], rtol=1e-12)
    np.testing.assert_allclose(mount.stiffness() @ q, 0.0, atol=1e-9 * float(jnp.abs(sup.matrix).max()))


def test_bad_inputs_name_the_field(rotor):
    h, seats = dp.table_6_2_housing()
    with pytest.raises(ValueError, match="seat"):
        HousingMount(rotor.component("pinion_support"), np.zeros((5, 10)))
    with pytest.raises(ValueError, match="ratio"):
        HousingExcitation(jnp.ones(10), 1.0, -1.0)
    with pytest.raises(ValueError, match="output"):
        HousingExcitation.at_output(h, "nowhere", 1.0, 1.2)
    with pytest.raises(ValueError, match="seats"):
        dp.attach_housing(rotor, h, {"mesh": seats["pinion_support"]})
    with pytest.raises(ValueError, match="unknown keys"):
        dp.table_6_1_rotor(torque=1.0)
    m, c, k = (np.array(a) for a in table_6_2_matrices())
    c[0, 1] = c[1, 0] = 50.0
    with pytest.raises(ValueError, match="classical"):
        modal_substructure(m, c, k)


@pytest.fixture(scope="module")
def driveline(rotor):
    """Rotor + identified housing (5 modes) + propeller shaft: 14 + 5 + 12 DOF."""
    h, seats = dp.identified_housing(5)
    shaft, joint = dp.table_7_1_shaft_parts()
    return dp.attach_propshaft(dp.attach_housing(rotor, h, seats), shaft, joint)


def _ni_from(system, hb, coeffs, omega, n_periods, n_transient, spp=64):
    """NI started on the harmonic-balance orbit; mesh force record of the last `n_periods`."""
    _, q, v, _ = hb.states(coeffs, omega)
    y0 = jnp.concatenate([q[0], v[0]])
    ss = hj.steady_state(
        system, omega, y0, n_transient=n_transient, n_record=n_periods, samples_per_period=spp, rtol=1e-10, atol=1e-10
    )
    assert bool(ss.ok)
    n = system.ndof
    fm = jax.vmap(lambda t, y: system.observables(t, y[:n], y[n:], omega)["mesh_force"])(ss.t, ss.y)
    return np.asarray(ss.t), np.asarray(fm)


@pytest.mark.slow
def test_hbm_matches_ni_on_the_full_driveline(driveline):
    """Dynamic mesh force (RMS of F_m - mean) of HBM and NI within 0.5 % at 6 mesh frequencies."""
    R = 8
    cond, aft = CondensedHarmonicBalance(R), HarmonicBalance(R)
    assert driveline.ndof == 31
    for hz in (60.0, 150.0, 230.0, 320.0, 480.0, 700.0):
        w = driveline.hz_to_omega(hz)
        sol = solve_hbm(driveline, w, cond)
        assert bool(sol.converged), hz
        f_hbm = np.asarray(_mesh_force(driveline, aft, sol.coeffs, w))
        _, f_ni = _ni_from(driveline, aft, sol.coeffs, w, 2, 40)
        d_hbm, d_ni = np.std(f_hbm), np.std(f_ni)
        assert abs(d_ni / d_hbm - 1) < 5e-3, (hz, d_hbm, d_ni)
        assert abs(np.mean(f_ni) / np.mean(f_hbm) - 1) < 1e-4


@pytest.mark.slow
def test_period_5_external_excitation_matches_ni():
    """2000 N at 360 Hz on the housing with a 300 Hz mesh: the period is 5 mesh periods (ν = 5);
    HBM's 360 Hz line of the mesh force and its RMS against NI over the same 5 periods."""
    system = dp.ch6_external("point2", ratio=6 / 5, n_modes=5)
    nu, R = 5, 15
    cond, aft = CondensedHarmonicBalance(R, subharmonic=nu), HarmonicBalance(R, subharmonic=nu)
    w = system.hz_to_omega(300.0)
    sol = solve_hbm(system, w, cond)
    assert bool(sol.converged)
    f_hbm = np.asarray(_mesh_force(system, aft, sol.coeffs, w))
    t, f_ni = _ni_from(system, aft, sol.coeffs, w, nu, 40, spp=32)
    line = lambda f: 2 * np.abs(np.fft.rfft(f - f.mean())[6]) / f.size  # harmonic 6 of 60 Hz
    assert line(f_hbm) > 1.0  # the external line is there (N)
    np.testing.assert_allclose(line(f_ni), line(f_hbm), rtol=5e-3)
    np.testing.assert_allclose(np.std(f_ni), np.std(f_hbm), rtol=5e-3)
    # housing accelerations at one instant agree with the HBM second derivative
    _, q, v, a = aft.states(sol.coeffs, w)
    acc = housing_accelerations(system, 0.0, q[0], v[0], w)
    comp, idx = system.component("housing"), np.asarray(system.dof_maps[system.component_names.index("housing")])
    ref = comp.response((a[0] * system.scaling.coordinate / system.scaling.time**2)[idx])
    np.testing.assert_allclose(acc, ref, rtol=0, atol=1e-6 * float(jnp.abs(ref).max()))


@pytest.mark.slow
def test_floquet_matches_flow_monodromy(rotor):
    """Multipliers of the HBM orbit (rotor + Table 6.2 housing, 5 modes) against the
    finite-difference monodromy of the diffrax period map."""
    h, seats = dp.table_6_2_housing(5)
    system = dp.attach_housing(rotor, h, seats)
    R = 8
    cond, aft = CondensedHarmonicBalance(R), HarmonicBalance(R)
    w = system.hz_to_omega(180.0)
    sol = solve_hbm(system, w, cond)
    assert bool(sol.converged)
    fl = floquet(system, aft, sol.coeffs, w, n_steps=256)
    _, q, v, _ = aft.states(sol.coeffs, w)
    mono = hj.flow_monodromy(system, jnp.concatenate([q[0], v[0]]), w)
    mu_ref = np.asarray(system_multipliers(system, mono))
    mu = np.asarray(fl.multipliers)
    np.testing.assert_allclose(np.abs(mu[:8]), np.abs(mu_ref[:8]), atol=1e-4)
    assert bool(fl.stable)


def test_default_floquet_steps_resolve_every_multiplier(rotor):
    """The bare Table 6.1 rotor at 60 Hz mesh frequency (long period, the mesh mode many
    radians per step): every multiplier of the default-step structured monodromy against the
    finite-difference flow monodromy (its own error about 2e-7) and against 1024 steps. With
    the mesh damping collocated instead of in the structure's exact linear part, the default
    steps missed a multiplier of modulus 0.012 by 2e-5 here (7.5e-9 with it), and a pair of
    modulus 0.155 by 5e-3 on the coupled driveline at 50 Hz."""
    R = 6
    cond, aft = CondensedHarmonicBalance(R), HarmonicBalance(R)
    w = rotor.hz_to_omega(60.0)
    sol = solve_hbm(rotor, w, cond)
    assert bool(sol.converged)
    mu = floquet(rotor, aft, sol.coeffs, w).multipliers
    fine = floquet(rotor, aft, sol.coeffs, w, n_steps=1024).multipliers
    _, q, v, _ = aft.states(sol.coeffs, w)
    flow = system_multipliers(rotor, hj.flow_monodromy(rotor, jnp.concatenate([q[0], v[0]]), w))
    assert matched_distance(mu, fine) < 1e-7
    assert matched_distance(mu, flow) < 1e-6
