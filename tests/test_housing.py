"""Rigid-body interpolation (eqs 6.18-6.21), housing substructure (6.22-6.23), coupling (6.24-6.26)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import hypoidjax as hj
from hypoidjax._components import housing as hs


FREQS = np.linspace(10.0, 1500.0, 60)


def test_rigid_body_matrix_is_small_rotation():
    # Compare with the exact rotation of offsets for a tiny rotation vector.
    rng = np.random.default_rng(1)
    pts, ref = rng.normal(size=(4, 3)), rng.normal(size=3)
    u, th = rng.normal(size=3) * 1e-7, rng.normal(size=3) * 1e-7
    G = np.asarray(hj.rigid_body_matrix(pts, ref))
    a = np.linalg.norm(th)
    k = th / a
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    Rm = np.eye(3) + np.sin(a) * Kx + (1 - np.cos(a)) * Kx @ Kx
    exact = ((pts - ref) @ Rm.T - (pts - ref) + u).ravel()
    assert np.allclose(G @ np.r_[u, th], exact, rtol=1e-6, atol=1e-20)
    # eq 6.21's x row: [1, 0, 0, 0, Z, -Y].
    r = pts[0] - ref
    assert np.allclose(G[0], [1, 0, 0, 0, r[2], -r[1]])


def test_rigid_body_interpolation_least_squares():
    rng = np.random.default_rng(2)
    pts, ref = rng.normal(size=(5, 3)), np.zeros(3)
    q = rng.normal(size=6)
    G = np.asarray(hj.rigid_body_matrix(pts, ref))
    P = np.asarray(hj.rigid_body_interpolation(pts, ref))
    assert np.allclose(P @ (G @ q), q)  # exact for rigid motion
    noise = rng.normal(size=15) * 1e-3
    q_noisy = P @ (G @ q + noise)
    assert np.allclose(G.T @ (G @ q_noisy - G @ q - noise), 0, atol=1e-12)  # normal equations


def test_rigid_body_interpolation_refuses_too_few_or_collinear_points():
    with pytest.raises(ValueError, match="points"):
        hj.rigid_body_interpolation(np.eye(3)[:2], np.zeros(3))
    with pytest.raises(ValueError, match="non-collinear"):
        hj.rigid_body_interpolation(np.outer(np.arange(4.0), [1, 2, 3]), np.zeros(3))


def test_modified_shapes_recover_housing_coordinates():
    # Points 1-4 (5-8) ride rigidly on the pinion (gear) boss: interpolation returns the ten
    # coordinates (rotations as θ = q/ℓ_r) and zero spin rotation.
    T = hs.table_6_2_spatial_map()
    phim = np.asarray(hj.modified_mode_shapes(T, hs.bearing_groups(), keep_dofs=[]))
    assert phim.shape == (12, 10)
    expect = np.zeros((12, 10))
    for g, dofs in enumerate((hs.PINION_DOFS, hs.GEAR_DOFS)):
        for j, d in enumerate(dofs):
            expect[6 * g + d, 5 * g + j] = 1.0 / hs.ROTATION_LENGTH if d >= 3 else 1.0
    assert np.allclose(phim, expect, atol=1e-12)


def _small_rotor():
    """A 3-DOF chain standing in for the geared rotor (its DOFs 1, 2 meet the housing)."""
    M = np.diag([2.0, 1.5, 1.0])
    K = 4e6 * np.array([[2.0, -1.0, 0.0], [-1.0, 2.0, -1.0], [0.0, -1.0, 1.0]])
    C = 1e-4 * K + 5.0 * M
    return M, C, K


LINK_K = np.diag([5e7, 8e7])
LINK_C = np.diag([200.0, 300.0])
DOFS1, DOFS2 = [1, 2], [0, 7]


def _frf(M, C, K, rows, col, freqs=FREQS):
    return hj.receptance(M, C, K, freqs, rows, [col])[:, :, 0]


def test_direct_coupling_block_pattern_eq_6_24():
    M1, C1, K1 = _small_rotor()
    M2, C2, K2 = (np.asarray(a) for a in hj.table_6_2_matrices())
    M, C, K = (np.asarray(a) for a in hj.couple_direct((M1, C1, K1), (M2, C2, K2), DOFS1, DOFS2, LINK_K, LINK_C))
    # Hand assembly: K_link on x1,coup (+), on x2,coup (+), -K_link across.
    Kh = np.zeros((13, 13))
    Kh[:3, :3], Kh[3:, 3:] = K1, K2
    i1, i2 = np.array(DOFS1), 3 + np.array(DOFS2)
    Kh[np.ix_(i1, i1)] += LINK_K
    Kh[np.ix_(i2, i2)] += LINK_K
    Kh[np.ix_(i1, i2)] -= LINK_K
    Kh[np.ix_(i2, i1)] -= LINK_K
    assert np.allclose(K, Kh)
    assert np.allclose(M[:3, 3:], 0)


def test_modal_coupling_all_modes_equals_direct():
    M1, C1, K1 = _small_rotor()
    M2, C2, K2 = hj.table_6_2_matrices()
    housing = hj.HousingSubstructure(1500.0 * np.arange(1, 11), np.full(10, 0.05), np.eye(10))
    direct = hj.couple_direct((M1, C1, K1), (M2, C2, K2), DOFS1, DOFS2, LINK_K, LINK_C)
    modal = hj.couple_modal((M1, C1, K1), DOFS1, housing, DOFS2, LINK_K, LINK_C)
    # FRFs at the rotor DOFs and at housing DOF 0 (modal: expand with Φ).
    Hd = _frf(*direct, [0, 1, 2, 3], 0)
    Hm = _frf(*modal, [0, 1, 2, 3], 0)
    assert np.allclose(Hm, Hd, rtol=1e-10, atol=0)


def test_partial_modal_coupling_is_ritz_projection_and_clamped_gear_side():
    M1, C1, K1 = _small_rotor()
    M2, C2, K2 = hj.table_6_2_matrices()
    housing = hj.HousingSubstructure(1500.0 * np.arange(1, 6), np.full(5, 0.05), np.eye(10)[:, :5])
    modal = hj.couple_modal((M1, C1, K1), DOFS1, housing, DOFS2, LINK_K, LINK_C)
    direct = hj.couple_direct((M1, C1, K1), (M2, C2, K2), DOFS1, DOFS2, LINK_K, LINK_C)
    T = np.asarray(hj.coupling_transform(3, housing))
    ritz = [T.T @ np.asarray(a) @ T for a in direct]
    for a, b in zip(modal, ritz):
        assert np.allclose(np.asarray(a), b, rtol=1e-12, atol=1e-9)
    # For grounded oscillators, dropping modes 6-10 clamps housing DOFs 6-10: the same as
    # coupling to the housing with those DOFs removed and the link there grounded.
    keep = np.r_[0:3, 3:8]
    clamped = [np.asarray(a)[np.ix_(keep, keep)] for a in direct]
    assert np.allclose(_frf(*modal, [0, 1, 2], 1), _frf(*clamped, [0, 1, 2], 1), rtol=1e-10, atol=0)
    # ... and differs from the full coupling (the gear-side housing flexibility is lost).
    full = _frf(*direct, [0, 1, 2], 1)
    assert not np.allclose(_frf(*modal, [0, 1, 2], 1), full, rtol=1e-3)


def test_substructure_physical_and_state_space():
    M2, C2, K2 = (np.asarray(a) for a in hj.table_6_2_matrices())
    rng = np.random.default_rng(3)
    Q = np.linalg.qr(rng.normal(size=(10, 10)))[0]  # a rotated coordinate set: Φ = Qᵀ
    housing = hj.HousingSubstructure(1500.0 * np.arange(1, 11), np.full(10, 0.05), Q.T)
    M, C, K = (np.asarray(a) for a in housing.physical_matrices())
    assert np.allclose(M, Q.T @ M2 @ Q) and np.allclose(K, Q.T @ K2 @ Q, rtol=1e-10) and np.allclose(C, Q.T @ C2 @ Q)
    A, B = (np.asarray(a) for a in housing.state_space())
    lam = np.linalg.eigvals(-np.linalg.solve(A, B))
    wn = np.sort(np.abs(lam))[::2]
    assert np.allclose(wn, 1500.0 * np.arange(1, 11), rtol=1e-9)
    assert np.allclose(-lam.real / np.abs(lam), 0.05)
    # Substructure FRF = physical receptance.
    assert np.allclose(housing.frf(FREQS), hj.receptance(M2, C2, K2, FREQS, Q.T, None), rtol=1e-9)


def test_substructure_from_identified_model_recovers_table_6_2():
    # Identify from the 42 synthetic FRFs, interpolate the bearing coordinates, build the
    # physical housing: K and C come back as Table 6.2 (diagonal 2.25e6 i², 150 i).
    Mh, Ch, Kh, T, inputs = hj.table_6_2_example()
    f = np.arange(5.0, 2600.0, 5.0)
    idn = hj.identify_modes(f, hj.receptance(Mh, Ch, Kh, f, T, inputs), 10, inputs, max_order=20)
    phim = hj.modified_mode_shapes(idn.model.shapes, hs.bearing_groups(), keep_dofs=[])
    rows = [d for d in hs.PINION_DOFS] + [6 + d for d in hs.GEAR_DOFS]
    scale = np.where(np.r_[hs.PINION_DOFS, hs.GEAR_DOFS] >= 3, hs.ROTATION_LENGTH, 1.0)
    housing = hj.HousingSubstructure.from_modal(idn.model, shapes=np.asarray(phim)[rows] * scale[:, None])
    M, C, K = (np.asarray(a) for a in housing.physical_matrices())
    assert np.allclose(M, np.eye(10), atol=1e-6)
    assert np.allclose(K, np.asarray(Kh), atol=1e-6 * np.asarray(Kh).max())
    assert np.allclose(C, np.asarray(Ch), atol=1e-6 * np.asarray(Ch).max())


def test_coupling_is_differentiable_in_modal_parameters():
    M1, C1, K1 = _small_rotor()

    def first_freq(w):
        housing = hj.HousingSubstructure(w, jnp.full(3, 0.05), jnp.eye(10)[:, :3])
        M, _, K = hj.couple_modal((M1, C1, K1), DOFS1, housing, DOFS2, LINK_K, LINK_C)
        return jnp.linalg.eigvalsh(
            jnp.linalg.solve(jnp.linalg.cholesky(M), jnp.linalg.solve(jnp.linalg.cholesky(M), K).T)
        )[0]

    w = jnp.array([1500.0, 3000.0, 4500.0])
    g = jax.grad(first_freq)(w)
    eps = 1e-3
    fd = (first_freq(w.at[0].add(eps)) - first_freq(w.at[0].add(-eps))) / (2 * eps)
    assert np.isclose(g[0], fd, rtol=1e-5)


def test_bad_input_refused():
    with pytest.raises(ValueError, match=r"HousingSubstructure\(zeta=...\)"):
        hj.HousingSubstructure(np.ones(2), np.array([0.1, -0.1]), np.ones((4, 2)))
    with pytest.raises(ValueError, match=r"HousingSubstructure\(shapes=...\)"):
        hj.HousingSubstructure(np.ones(2), np.zeros(2), np.ones((4, 3)))
    h = hj.HousingSubstructure(np.ones(2), np.zeros(2), np.ones((4, 2)))
    with pytest.raises(ValueError, match="physical_matrices"):
        h.physical_matrices()
    for n in (0, 3):
        with pytest.raises(ValueError, match=r"truncate\(n_modes=...\)"):
            h.truncate(n)
    assert h.truncate(1).n_modes == 1
    sys1 = _small_rotor()
    with pytest.raises(ValueError, match=r"couple_modal\(housing_dofs=...\)"):
        hj.couple_modal(sys1, [1, 2], h, [0, 9], LINK_K, LINK_C)
    with pytest.raises(ValueError, match=r"couple_direct\(dofs1=...\)"):
        hj.couple_direct(sys1, sys1, [1, 5], [0, 1], LINK_K, LINK_C)
    with pytest.raises(ValueError, match=r"couple_direct\(k_link=...\)"):
        hj.couple_direct(sys1, sys1, [1, 2], [0, 1], np.eye(3), LINK_C)


def test_study_ch6_housing_identification(tmp_path):
    from hypoidjax.studies import run_study

    s = run_study("ch6-housing-identification", tmp_path, quick=True)
    lines = (tmp_path / "poles.csv").read_text().splitlines()
    assert lines[0].startswith("mode,freq_hz,damping_ratio") and len(lines) == 11
    assert s["noise_free"]["max_freq_rel_err"] < 1e-6
    assert s["noisy_efrf"]["max_freq_rel_err"] < 5e-3
    assert s["recovered_table_6_2"]["noise_free"]["max_rel_err_K_diag"] < 1e-6
    for name in ("frf_fit.png", "poles.png", "efrf_mode6.png", "summary.json"):
        assert (tmp_path / name).exists()
