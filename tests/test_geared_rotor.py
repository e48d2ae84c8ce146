"""The 14-DOF geared rotor of chapter 5: structure, modes, statics, limits, HBM against NI and Floquet."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg
from helpers import matched_distance

import hypoidjax as hj
from hypoidjax._components.bearing import kxx_over_angle, table_bearing
from hypoidjax._solvers.observables import observable_statistics, record_statistics, sample_solution
from hypoidjax._systems.geared_rotor import spin_radii
from hypoidjax._systems.rotor_presets import BEARING_CALIBRATION, TABLE_5_1, table_5_1_mesh, table_5_1_supports


HB = hj.HarmonicBalance(8)


@pytest.fixture(scope="module")
def light():
    return hj.preset("ch5-light-ti")


@pytest.fixture(scope="module")
def heavy_tv():
    return hj.preset("ch5-heavy-tv")


@eqx.filter_jit
def _identity_sides(system, t, q, v, w):
    st = system.structure()
    lhs = system.force(t, q, v, w)
    g = system.reduced_force(t, st.basis.T @ q, st.basis.T @ v, w)
    return lhs, system.external_force(t, w) - st.C @ v - st.K @ q + st.basis @ g


@pytest.mark.parametrize("name", ["light", "heavy_tv"])
def test_structure_identity_at_random_states(name, request):
    rotor = request.getfixturevalue(name)
    q0 = jnp.zeros(14).at[rotor.dof("theta_pz")].set(1.3)  # drive flank in contact (internal unit b)
    for k in jax.random.split(jax.random.PRNGKey(3), 4):
        dq, v, tw = jax.random.normal(k, (3, 14))
        lhs, rhs = _identity_sides(rotor, 2.0 * abs(tw[0]), q0 + dq, v, 0.5 + abs(tw[1]))
        np.testing.assert_allclose(lhs, rhs, rtol=1e-11, atol=1e-11 * float(jnp.max(jnp.abs(lhs))))
    m = rotor.structure().basis.shape[1]
    assert m == (2 if name == "light" else 12)  # mesh (drive, coast) plus 5 + 5 bearing coordinates


def test_rigid_mode_is_the_free_chain_rotation(light):
    st = light.structure()
    assert light.n_rigid == 1
    r = st.rigid_modes[:, 0]
    np.testing.assert_allclose(st.K @ r, 0.0, atol=1e-12)
    np.testing.assert_allclose(st.basis.T @ r, 0.0, atol=1e-12)  # δ unchanged on both flanks
    rs = light.physical_coordinates(r)
    lp, lg = spin_radii(light.mesh)
    spins = np.array([light.dof(n) for n in ("theta_E", "theta_pz", "theta_gz", "theta_L")])
    np.testing.assert_allclose(rs[spins] / rs[spins[0]], [1.0, 1.0, -lp / lg, -lp / lg], rtol=1e-10)
    others = np.setdiff1d(np.arange(14), spins)
    np.testing.assert_allclose(rs[others], 0.0, atol=1e-12 * float(jnp.max(jnp.abs(rs))))
    # the applied torques do no work along it (static equilibrium is possible)
    np.testing.assert_allclose(r @ light.external_force(0.0, 1.0), 0.0, atol=1e-12)


def hand_assembled(rotor):
    """M and K of eqs 5.12-5.13 plus the mean mesh stiffness, from Table 5.1 and the parts."""
    t = TABLE_5_1
    mp, mg = t["pinion_mass"], t["gear_mass"]
    M = np.diag(
        [
            t["engine_inertia"],
            mp,
            mp,
            mp,
            t["pinion_bending_inertia"],
            t["pinion_bending_inertia"],
            t["pinion_spin_inertia"],
        ]
        + [mg, mg, mg, t["gear_bending_inertia"], t["gear_bending_inertia"], t["gear_spin_inertia"], t["load_inertia"]]
    )
    K = np.zeros((14, 14))
    ke, kl = t["input_stiffness"], t["output_stiffness"]
    K[np.ix_([0, 6], [0, 6])] += ke * np.array([[1, -1], [-1, 1]])
    K[np.ix_([12, 13], [12, 13])] += kl * np.array([[1, -1], [-1, 1]])
    ps, gs = table_5_1_supports("ti")
    K[1:7, 1:7] += np.asarray(ps.stiffness())
    K[7:13, 7:13] += np.asarray(gs.stiffness())
    fl = rotor.mesh.drive
    hp, hg = fl.h_vectors(0.0)
    h = np.concatenate([hp, hg])
    K[1:13, 1:13] += float(fl.stiffness[0]) * np.outer(h, h)
    return M, K


def test_natural_frequencies_and_modes_against_hand_assembly(light):
    M, K = hand_assembled(light)
    lam, phi = scipy.linalg.eigh(K, M)
    ref = np.sqrt(np.clip(lam[1:], 0, None)) / (2 * np.pi)
    f, shapes = light.natural_frequencies()
    print("natural frequencies [Hz]:", np.round(f, 1))
    np.testing.assert_allclose(f, ref, rtol=1e-9)
    assert abs(lam[0]) < 1e-6 * lam[-1]  # the free rotation
    for i in range(f.size):
        mac = (phi[:, i + 1] @ M @ shapes[:, i]) ** 2 / (
            (phi[:, i + 1] @ M @ phi[:, i + 1]) * (shapes[:, i] @ M @ shapes[:, i])
        )
        close = np.sum(np.abs(ref - ref[i]) < 1e-6 * ref[i]) > 1
        assert close or mac > 1 - 1e-9
    # the engine-side and load-side torsion and the mesh mode lie in the 0-800 Hz band of Figs 5.8-5.14
    assert f[0] < 60 and np.sum(f < 800) >= 6


@eqx.filter_jit
def _mean_mesh_force(rotor, q):
    t = rotor.period(1.0) * jnp.arange(16) / 16
    return jnp.mean(jax.vmap(lambda ti: rotor.observables(ti, q, jnp.zeros(14), 1.0)["mesh_force"])(t))


@pytest.mark.slow
def test_static_equilibrium_carries_the_torque(light, heavy_tv):
    for rotor in (light, heavy_tv):
        q = rotor.reference_state()
        np.testing.assert_allclose(rotor.mean_force(q), 0.0, atol=1e-9)
        fbar = rotor.static_mesh_force()
        np.testing.assert_allclose(_mean_mesh_force(rotor, q), fbar, rtol=1e-9)
        # the pinion's bearings carry the mesh force on the pinion: shaft statics (sum of the
        # bearing load increments = support force) and body statics (= -n_p F̄)
        sup = rotor.component("pinion_support")
        qp = rotor.physical_coordinates(q)[1:7]
        w = 1.0 / rotor.scaling.time
        if isinstance(sup, hj.TimeVaryingSupport):
            react, k6 = sup.reactions(0.0, qp, w), sup.matrix_at(0.0, w)
        else:
            react, k6 = sup.reactions(qp), sup.stiffness()
        carried = jnp.sum(react[:, :3] - sup.operating_loads[:, :3], axis=0)
        np.testing.assert_allclose(carried, (k6 @ qp)[:3], rtol=1e-9, atol=1e-9 * fbar)
        if not isinstance(sup, hj.TimeVaryingSupport):
            n_p = rotor.component("mesh").h_mean("drive")[:3]
            np.testing.assert_allclose(carried, -n_p * fbar, rtol=1e-8, atol=1e-8 * fbar)


def test_bearing_calibration_reproduces_fig_5_6_band():
    b = table_bearing(1, length_factor=BEARING_CALIBRATION["length_factor"])
    _, k, _ = kxx_over_angle(b, 2500.0, BEARING_CALIBRATION["radial_to_axial"] * 2500.0)
    np.testing.assert_allclose([k.min(), k.max()], [2510e6, 2550e6], rtol=2e-3)


@pytest.mark.slow
def test_no_contact_loss_hbm_equals_linear_receptance(light):
    rotor = hj.table_5_1_rotor(load="light", engine_torque=400.0)  # TI mesh, heavy load: never leaves contact
    hb = HB
    fl = rotor.mesh.drive
    hp, hg = fl.h_vectors(0.0)
    h = np.concatenate([hp, hg])
    c_m, k_m, amp = float(fl.damping[0]), float(fl.stiffness[0]), float(fl.te[2])
    M = np.asarray(rotor.assembled("mass"))
    K = np.asarray(rotor.assembled("stiffness"))
    C = np.array(rotor.assembled("damping"))
    i = rotor.component_names.index("mesh")
    idx = np.asarray(rotor.dof_maps[i])
    C[np.ix_(idx, idx)] -= np.asarray(rotor.components[i].damping())  # the structural damping alone
    C[1:13, 1:13] += c_m * np.outer(h, h)  # and the mesh's viscous damping, written out
    for hz in (90.0, 250.0, 420.0):
        w = rotor.hz_to_omega(hz)
        sol = hj.solve_hbm(rotor, w, hb)
        assert bool(sol.converged)
        coeffs = rotor.physical_coordinates(sol.coeffs)
        om = 2 * np.pi * hz
        # e0 = A sin ωt enters as h (k e0 + c ė0) = Re[h (c A ω - i k A) e^{iωt}]
        f = np.zeros(14, complex)
        f[1:13] = h * (c_m * amp * om - 1j * k_m * amp)
        Q = np.linalg.solve(K - om**2 * M + 1j * om * C, f)
        ref = np.stack([Q.real, -Q.imag])
        scale = np.max(np.abs(ref))
        np.testing.assert_allclose(coeffs[1:3], ref, rtol=0, atol=1e-8 * scale)
        np.testing.assert_allclose(coeffs[3:], 0.0, atol=1e-8 * scale)


def rigid_soft_rotor(**kw):
    """Stiff supports, soft engine/load shafts, no structural damping: the torsional pair's limit."""
    t = TABLE_5_1
    mesh = table_5_1_mesh(load="light", **kw)
    rigid = hj.Support(
        np.diag([1e12, 1e12, 1e12, 1e10, 1e10, 0.0]), np.zeros((1, 5, 5)), np.zeros((1, 6, 6)), np.zeros((1, 5)), (1,)
    )
    rigid_g = hj.Support(
        np.diag([1e12, 1e12, 1e12, 1e10, 1e10, 0.0]), np.zeros((1, 5, 5)), np.zeros((1, 6, 6)), np.zeros((1, 5)), (3,)
    )
    return hj.GearedRotor.build(
        mesh=mesh,
        pinion=hj.RigidBody(t["pinion_mass"], t["pinion_bending_inertia"], t["pinion_spin_inertia"]),
        gear=hj.RigidBody(t["gear_mass"], t["gear_bending_inertia"], t["gear_spin_inertia"]),
        pinion_support=rigid,
        gear_support=rigid_g,
        engine_inertia=t["engine_inertia"],
        load_inertia=t["load_inertia"],
        input_stiffness=10.0,
        output_stiffness=10.0,
        engine_torque=25.0,
        structural_damping_ratio=0.0,
    )


@pytest.mark.slow
def test_rigid_supports_reproduce_the_torsional_pair():
    rotor = rigid_soft_rotor()
    t = TABLE_5_1
    pair = hj.reduce_to_torsional(rotor.mesh, Ip=t["pinion_spin_inertia"], Ig=t["gear_spin_inertia"], Tp=25.0)
    np.testing.assert_allclose(float(pair.scales.omega_n) * float(rotor.scaling.time), 1.0, rtol=1e-12)
    hb = HB
    b = float(rotor.mesh.backlash)
    pz = rotor.dof("theta_pz")
    q_ref = rotor.reference_state()
    for w in (0.5, 0.6, 0.8):  # Ω = 1 is the pair's ωn; below its contact-loss range
        ps = hj.solve_hbm(pair, w, hb)
        assert bool(ps.converged), w
        mean, rms, _, xlow = hj.signal_statistics(hb, ps.coeffs)
        # start: the pair's x̃ + ẽ on the pinion spin (δ/b = θpz + θgz in the rotor's units)
        x = ps.coeffs[:, 0] + jnp.zeros(hb.ncoeff).at[: pair.te.coeffs.size].set(pair.te.coeffs)[: hb.ncoeff]
        start = jnp.zeros((hb.ncoeff, 14)).at[0].set(q_ref).at[1:, pz].set(x[1:])
        rs = hj.solve_hbm(rotor, w, hb, start)
        assert bool(rs.converged), w
        st = observable_statistics(rotor, hb, rs.coeffs, w)["mesh_deflection"]
        # the pair's x̃ = (δ - e)/b; the soft shafts (10 N m/rad against the mesh's 5e4 N m/rad)
        # and stiff supports (1e12 N/m) leave differences of order 1e-4
        np.testing.assert_allclose(float(st["mean"]) / b, float(mean), rtol=1e-4)
        np.testing.assert_allclose(float(st["rms"]) / b, float(rms), rtol=2e-3)
        np.testing.assert_allclose(float(st["min"]) / b, float(xlow), rtol=2e-3, atol=2e-3)


def _union(ranges, slack=1e-9):
    out: list[list[float]] = []
    for lo, hi in sorted(ranges):
        if out and lo <= out[-1][1] + slack:
            out[-1][1] = max(out[-1][1], hi)
        else:
            out.append([lo, hi])
    return out


@pytest.mark.slow
def test_rigid_supports_branch_matches_the_pair_in_folds_and_stability():
    """Through the contact-loss range: the same folds, unstable (saddle) ranges and peak DTE."""
    rotor = rigid_soft_rotor()
    t = TABLE_5_1
    pair = hj.reduce_to_torsional(rotor.mesh, Ip=t["pinion_spin_inertia"], Ig=t["gear_spin_inertia"], Tp=25.0)
    kw = dict(harmonics=8, samples=64, max_step_omega=0.01)
    pb = hj.continuation(pair, 0.6, 1.4, **kw)
    rb = hj.continuation(rotor, 0.6, 1.4, dof=rotor.dof("theta_pz"), **kw)
    pf, rf = np.array(pb.turning_points()), np.array(rb.turning_points())
    assert pf.size >= 2 and pf.size == rf.size, (pf, rf)
    np.testing.assert_allclose(rf, pf, rtol=2e-3)
    # unstable Ω ranges as a union (the rotor's near-neutral shaft modes may split a range
    # into pieces of different kinds at the same Ω)
    p_un, r_un = _union(pb.unstable_ranges()), _union(rb.unstable_ranges())
    assert len(p_un) == len(r_un) >= 1, (p_un, r_un)
    np.testing.assert_allclose(np.array(r_un), np.array(p_un), rtol=2e-3)
    # the peak DTE: the pair's located peak against the rotor's (δ - e)/b solved at its Ω
    b = float(rotor.mesh.backlash)
    pk = pb.peak()
    i = int(np.argmin(np.abs(np.asarray(rb.omega)[: len(rb)] - float(pk.omega))))
    hb = hj.HarmonicBalance(8, 64)
    sol = hj.solve_hbm(rotor, pk.omega, hb, rb.coeffs[i])
    assert bool(sol.converged)
    st = observable_statistics(rotor, hb, sol.coeffs, pk.omega)["mesh_deflection"]
    np.testing.assert_allclose(float(st["rms"]) / b, float(pk.rms), rtol=2e-3)


def _hbm_point(rotor, hz, start=None):
    w = rotor.hz_to_omega(hz)
    sol = hj.solve_hbm(rotor, w, HB, start)
    return w, sol


@pytest.mark.slow
def test_hbm_against_ni_at_eight_mesh_frequencies(light):
    """Dynamic mesh force (RMS of F_m - mean) within 0.5 % at 8 frequencies, impacting ones included."""
    hz = (150.0, 200.0, 260.0, 300.0, 340.0, 357.0, 365.0, 374.0, 430.0)
    start = None
    impacting = 0
    for f in hz:
        w, sol = _hbm_point(light, f, start)
        assert bool(sol.converged), f
        start = sol.coeffs
        stats = observable_statistics(light, HB, sol.coeffs, w)
        fl = hj.floquet(light, HB, sol.coeffs, w)
        if float(stats["mesh_deflection"]["min"]) < float(light.mesh.backlash):
            impacting += 1
        if not bool(fl.stable):
            continue
        _, q, v = sample_solution(HB, sol.coeffs, w, 1)
        y0 = jnp.concatenate([q[0], v[0]])
        ss = hj.steady_state(light, w, y0, n_transient=30, n_record=10, samples_per_period=128, rtol=1e-9, atol=1e-9)
        assert bool(ss.ok)
        ni = record_statistics(light, ss)["mesh_force"]["rms"]
        hbm = stats["mesh_force"]["rms"]
        print(f"{f:6.1f} Hz: dynamic mesh force HBM {float(hbm):9.2f} N, NI {float(ni):9.2f} N")
        np.testing.assert_allclose(float(hbm), float(ni), rtol=5e-3)
    assert impacting >= 3


@pytest.fixture(scope="module")
def impacting_solution(light):
    w, sol = _hbm_point(light, 340.0)
    w, sol = _hbm_point(light, 365.0, sol.coeffs)  # single-sided impacts, stable (branch of the notebook)
    assert bool(sol.converged)
    assert float(observable_statistics(light, HB, sol.coeffs, w)["mesh_deflection"]["min"]) < float(light.mesh.backlash)
    return w, sol


@pytest.mark.slow
def test_autodiff_jacobian_against_finite_differences(light, impacting_solution):
    w, sol = impacting_solution
    r, jx, jw = HB.linearise(light, sol.coeffs, w)
    u = jax.random.normal(jax.random.PRNGKey(0), sol.coeffs.shape)
    eps = 1e-6
    fd = (HB.residual(light, sol.coeffs + eps * u, w) - HB.residual(light, sol.coeffs - eps * u, w)).ravel() / (2 * eps)
    np.testing.assert_allclose(jx @ u.ravel(), fd, rtol=0, atol=1e-6 * float(jnp.max(jnp.abs(fd))))
    fdw = (HB.residual(light, sol.coeffs, w + eps) - HB.residual(light, sol.coeffs, w - eps)).ravel() / (2 * eps)
    np.testing.assert_allclose(jw, fdw, rtol=0, atol=1e-6 * float(jnp.max(jnp.abs(fdw))))


@pytest.mark.slow
def test_floquet_against_flow_monodromy(light, impacting_solution):
    w, sol = impacting_solution
    fl = hj.floquet(light, HB, sol.coeffs, w, n_steps=256)
    _, q, v = sample_solution(HB, sol.coeffs, w, 1)
    y0 = jnp.concatenate([q[0], v[0]])
    mono = hj.flow_monodromy(light, y0, w)
    mu_hbm = np.sort_complex(np.asarray(jnp.linalg.eigvals(fl.monodromy)))
    mu_ni = np.sort_complex(np.asarray(jnp.linalg.eigvals(mono)))
    # the rigid rotation gives a double multiplier at 1 in both
    assert np.sum(np.abs(mu_ni - 1) < 1e-4) >= 2 and np.sum(np.abs(mu_hbm - 1) < 1e-4) >= 2
    lead = lambda mu: np.sort(np.abs(mu))[::-1][:6]
    print("leading |μ| HBM:", lead(mu_hbm), " flow:", lead(mu_ni))
    np.testing.assert_allclose(lead(mu_hbm), lead(mu_ni), atol=2e-3)


@pytest.mark.slow
def test_piecewise_constant_monodromy_is_exact(light, impacting_solution):
    """The light rotor's mesh has constant stiffness, damping and geometry: its Jacobian only
    changes at the contacts, and Floquet propagates each interval between them with one
    exponential. Already at 32 grid steps that equals the dense Magnus product at 2048 (itself
    converged to 1e-12); the heavy (time-varying) mesh and the roller-orbit bearings are not
    piecewise constant and keep the stepping paths."""
    from hypoidjax._solvers.floquet import _dense_monodromy, _piecewise_constant_monodromy

    assert light.jacobian_piecewise_constant()
    assert not hj.preset("ch5-heavy-ti").jacobian_piecewise_constant()
    assert not hj.preset("ch5-light-tv").jacobian_piecewise_constant()
    w, sol = impacting_solution
    vm = light.frozen().variational_model()
    mono = lambda f, n: eqx.filter_jit(lambda c, w: f(vm, HB, c, w, n))(sol.coeffs, w)
    ref = mono(_dense_monodromy, 2048)
    scale = float(jnp.max(jnp.abs(ref)))
    for n in (32, 64):
        np.testing.assert_allclose(mono(_piecewise_constant_monodromy, n), ref, rtol=0, atol=1e-10 * scale)
    default = hj.floquet(light, HB, sol.coeffs, w).monodromy  # dispatches to the exact path
    np.testing.assert_allclose(default, mono(_piecewise_constant_monodromy, 64), rtol=0, atol=1e-12 * scale)


@pytest.mark.slow
def test_branch_multipliers_share_the_contact_spectrum(light, impacting_solution):
    """Points that never leave contact get their multipliers as ``exp(λ T)`` from one
    eigendecomposition for the whole branch (`branch_multipliers`); they, and an impacting
    point propagated with the crossings found in the first pass, equal the per-point
    monodromy's multipliers (`floquet`)."""
    from hypoidjax._solvers.floquet import _all_switch_crossings, branch_multipliers

    w2, sol2 = impacting_solution
    pts = [_hbm_point(light, hz) for hz in (160.0, 200.0)] + [(w2, sol2)]
    vm = light.frozen().variational_model()
    crossings = eqx.filter_jit(lambda c, w: _all_switch_crossings(vm, HB, c, w, 64)[2])
    for w, sol in pts[:2]:  # one contact state all period: the shared spectrum's case
        assert not bool(jnp.any(crossings(sol.coeffs, w)))
    assert bool(jnp.any(crossings(sol2.coeffs, w2)))
    coeffs = jnp.stack([s.coeffs for _, s in pts] + [pts[0][1].coeffs])  # one padding row
    omega = jnp.asarray([float(w) for w, _ in pts] + [float(pts[0][0])])
    mu = eqx.filter_jit(lambda c, o: branch_multipliers(light.frozen(), HB, lambda k: c[k], o, 3, 64))(coeffs, omega)
    assert mu.shape == (4, 26) and bool(jnp.all(jnp.isnan(mu[3])))
    for k, (w, sol) in enumerate(pts):
        ref = np.asarray(hj.floquet(light, HB, sol.coeffs, w).multipliers)
        got = np.asarray(mu[k])
        gap = lambda a, b: np.max(np.min(np.abs(a[:, None] - b[None, :]), axis=1))
        assert max(gap(got, ref), gap(ref, got)) < 1e-9, k
        np.testing.assert_allclose(np.abs(got), np.abs(ref), rtol=0, atol=1e-10)


def test_harmonic_balance_refuses_time_varying_bearings(heavy_tv):
    # Roller passes are not locked to the mesh: HBM needs the averaged supports.
    assert not heavy_tv.excitation_periodic() and heavy_tv.time_invariant().excitation_periodic()
    with pytest.raises(ValueError, match="time_invariant"):
        hj.continuation(heavy_tv, 0.5, 1.0, harmonics=2)
    with pytest.raises(ValueError, match="time_invariant"):
        hj.solve_hbm(heavy_tv, 0.5, hj.HarmonicBalance(2))


def test_time_invariant_and_config(heavy_tv):
    ti = heavy_tv.time_invariant()
    assert isinstance(ti, hj.GearedRotor)
    assert isinstance(ti.component("pinion_support"), hj.Support)
    assert isinstance(heavy_tv.component("gear_support"), hj.TimeVaryingSupport)
    assert ti.structure().basis.shape == (14, 2)
    with pytest.raises(ValueError, match="model.backlash"):
        hj.rotor_from_config({"kind": "geared-rotor", "preset": "ch5-light-ti", "backlash": -1.0})
    with pytest.raises(ValueError, match="model.nope"):
        hj.rotor_from_config({"preset": "ch5-light-ti", "nope": 1.0})
    with pytest.raises(ValueError, match="model.preset"):
        hj.rotor_from_config({"preset": "ch5-medium-ti"})


@pytest.mark.parametrize("name", ["light", "heavy_tv"])
def test_switch_functions_vanish_where_the_mesh_force_kinks(name, request):
    """The contact switches follow the transmission error e0(Ω t): along a line in q the force
    kinks exactly where a switch function vanishes (before, they used the mean e0 and missed
    the kink by up to te_amplitude, so Floquet split its steps at the wrong times)."""
    rotor = request.getfixturevalue(name)
    force = jax.jit(lambda t, q, w: rotor.force(t, q, jnp.zeros(14), w))
    gfun = jax.jit(lambda t, q, w: rotor.switch_functions(t, q, w))
    d = jnp.zeros(14).at[rotor.dof("theta_pz")].set(1.0)  # moves δ on both flanks
    for j, base in ((0, 1.0), (1, -1.0)):  # drive contact x_d = b, coast contact x_c = -b
        for t, w in ((0.3, 0.7), (1.9, 1.3)):
            q0 = jnp.zeros(14).at[rotor.dof("theta_pz")].set(base)
            g0, g1 = gfun(t, q0, w)[j], gfun(t, q0 + d, w)[j]
            s = float(-g0 / (g1 - g0))  # g is affine along the line at fixed t
            f = lambda x: np.asarray(force(t, q0 + x * d, w))
            eps = 1e-4
            kink = np.linalg.norm(f(s + eps) - 2 * f(s) + f(s - eps))
            # the same second difference a little away from the zero: the force is affine there
            away = np.linalg.norm(f(s + 5 * eps) - 2 * f(s + 4 * eps) + f(s + 3 * eps))
            slope = np.linalg.norm(f(s + 2 * eps) - f(s + eps)) / eps
            assert kink > 0.1 * slope * eps, (j, t, kink, slope * eps)
            assert away < 1e-6 * slope * eps, (j, t, away, slope * eps)


@pytest.mark.slow
@pytest.mark.parametrize("hz, crossings, tol", [(22.0, 0, 1e-10), (24.5, 2, 5e-6)])
def test_structured_floquet_against_the_exact_piecewise_path(light, hz, crossings, tol):
    """The light rotor's mesh has constant coefficients, so its exact piecewise-constant
    monodromy checks the structured collocation that the time-varying presets use, at the
    default 64 steps and the lowest resonance (about 6 radians of the 1.5-1.6 kHz modes per step):
    every multiplier, without contact loss and with it (24.5 Hz, unstable: |μ| 1.095). Before
    the mesh damping joined the exact linear part and the stages became three, the errors
    were 2.4e-5 and 3.8e-5."""
    from hypoidjax._solvers import floquet as F

    cond = hj.CondensedHarmonicBalance(8)
    w = light.hz_to_omega(hz)
    sol = hj.solve_hbm(light, w, cond)
    assert bool(sol.converged)
    fz = light.frozen()
    vm = fz.variational_model()
    assert int(jnp.sum(F._all_switch_crossings(vm, HB, sol.coeffs, w, 64)[2])) == crossings

    def multipliers(method):
        return np.asarray(F.system_multipliers(fz, method(vm, HB, sol.coeffs, w, 64)))

    err = matched_distance(multipliers(F._structured_monodromy), multipliers(F._piecewise_constant_monodromy))
    assert err < tol, err
