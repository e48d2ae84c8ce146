"""Mesh model: synthesis from contact cells (eqs 5.1-5.5), file format, pitch cones, reduction."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import hypoidjax  # noqa: F401  (x64)
from hypoidjax._components.mesh import MeshFlank, MeshModel
from hypoidjax._components.mesh_synthesis import (
    ContactData,
    MeshFrames,
    flank_from_contact,
    load_contact_data,
    save_contact_data,
    spiral_bevel_mesh,
    synthesise,
)
from hypoidjax._systems.builders import reduce_to_torsional, rigid_support_matrices, spin_radius_series


def _rot(axis, ang):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(ang) * K + (1 - np.cos(ang)) * K @ K


def line_contact(n=8, m=5, k0=6e7, k1=0.1):
    """Cells on a segment through R0 with a common normal n0; km = k0 (1 + k1 cos φ)."""
    phase = 2 * np.pi * np.arange(n) / n
    n0 = np.array([0.3, -0.2, 0.9])
    n0 /= np.linalg.norm(n0)
    u = np.cross(n0, [1.0, 0, 0])
    u /= np.linalg.norm(u)
    R0 = np.array([0.01, 0.05, 0.02])
    s = np.linspace(-0.01, 0.01, m)
    pos = R0 + (s[None, :, None] + 0.002 * np.sin(phase)[:, None, None]) * u
    f = 1000.0 * (1 + 0.3 * np.cos(s[None, :] * 200 + phase[:, None]))
    nor = np.broadcast_to(n0, (n, m, 3)).copy()
    F = f.sum(1)
    km = k0 * (1 + k1 * np.cos(phase))
    e0 = 2e-6 * np.sin(phase)
    data = ContactData(pos, nor, f, e0 + F / km, e0)
    centroid = np.einsum("nm,nmj->nj", f, pos) / F[:, None]
    return data, dict(n0=n0, centroid=centroid, F=F, km=km, e0=e0)


def test_synthesis_line_contact_closed_form():
    data, ref = line_contact()
    s = synthesise(data)
    np.testing.assert_allclose(s["force"], ref["F"], rtol=1e-12)
    np.testing.assert_allclose(s["n"], np.broadcast_to(ref["n0"], s["n"].shape), atol=1e-12)
    np.testing.assert_allclose(s["R"], ref["centroid"], atol=1e-12)  # centroid lies on the line
    np.testing.assert_allclose(s["km"], ref["km"], rtol=1e-9)
    np.testing.assert_allclose(s["pitch"], 0.0, atol=1e-12)


def test_synthesis_two_lines_meeting_at_a_point():
    """Two cells whose normals' lines cross at X: the resultant passes through X."""
    X = np.array([0.02, -0.01, 0.03])
    n1 = np.array([1.0, 0.2, 0.1])
    n1 /= np.linalg.norm(n1)
    n2 = np.array([0.7, -0.5, 0.3])
    n2 /= np.linalg.norm(n2)
    pos = np.array([[X - 0.01 * n1, X + 0.02 * n2]])
    f = np.array([[300.0, 500.0]])
    data = ContactData(pos, np.array([[n1, n2]]), f, np.array([1e-5]), np.array([0.0]))
    s = synthesise(data)
    F = 300 * n1 + 500 * n2
    R, n = np.asarray(s["R"][0]), np.asarray(s["n"][0])
    M = 300 * np.cross(pos[0, 0], n1) + 500 * np.cross(pos[0, 1], n2)
    np.testing.assert_allclose(np.cross(R, F), M, atol=1e-12)  # eq 5.3
    np.testing.assert_allclose(np.cross(X - R, n), 0.0, atol=1e-12)  # X on the line of action
    c = (300 * pos[0, 0] + 500 * pos[0, 1]) / 800
    np.testing.assert_allclose(np.dot(c - R, n), 0.0, atol=1e-12)  # nearest point to the centroid


def test_flank_fit_and_frames():
    data, ref = line_contact(n=12)
    rot = _rot([1, 2, 3], 0.7)
    frames = MeshFrames(rot, [0.0, 0.0, -0.05], _rot([0, 1, 0], np.pi / 2), [0.1, 0.0, 0.0])
    fl = flank_from_contact(data, frames, n_harmonics=2)
    np.testing.assert_allclose(fl.stiffness[:3], [6e7, 6e6, 0.0], rtol=1e-9, atol=1e-3)
    np_, rp, ng, rg = fl.geometry(0.0)
    np.testing.assert_allclose(np_, rot @ ref["n0"], atol=1e-9)
    np.testing.assert_allclose(ng, -_rot([0, 1, 0], np.pi / 2) @ ref["n0"], atol=1e-9)
    # λ = r × n is frame-independent in the sense of the moment about each frame's origin
    hp, _ = fl.h_vectors(0.3)
    assert hp.shape == (6,)


def test_file_roundtrip(tmp_path):
    data, _ = line_contact(n=4, m=3)
    for name in ("c.csv", "c.npz"):
        save_contact_data(tmp_path / name, {"drive": data, "coast": data})
        back = load_contact_data(tmp_path / name)
        for fld in ("position", "normal", "force", "te_loaded", "te_unloaded"):
            np.testing.assert_allclose(getattr(back["coast"], fld), getattr(data, fld), rtol=1e-12)


def test_bad_contact_data():
    data, _ = line_contact(n=4, m=3)
    with pytest.raises(ValueError, match="normal"):
        ContactData(data.position, 1.1 * data.normal, data.force, data.te_loaded, data.te_unloaded)
    with pytest.raises(ValueError, match="position"):
        ContactData(data.position.at[0, 0, 0].set(jnp.nan), data.normal, data.force, data.te_loaded, data.te_unloaded)
    with pytest.raises(ValueError, match="force"):
        ContactData(data.position, data.normal, -data.force, data.te_loaded, data.te_unloaded)
    with pytest.raises(ValueError, match="backlash"):
        MeshModel(spiral_bevel_mesh().drive, spiral_bevel_mesh().coast, 0.0)
    with pytest.raises(ValueError, match="spiral_angle"):
        spiral_bevel_mesh(spiral_angle=1.8)
    with pytest.raises(ValueError, match="face_width"):
        spiral_bevel_mesh(face_width=-0.01)


def test_spiral_bevel_geometry():
    rpm, ga, gb, beta, alpha = 0.035, 0.3, 1.27, 0.48, np.deg2rad(20)
    m = spiral_bevel_mesh(pinion_mean_radius=rpm, pitch_angles=(ga, gb), spiral_angle=beta)
    rgm = rpm / np.sin(ga) * np.sin(gb)
    for fl in (m.drive, m.coast):
        np_, rp, ng, rg = fl.geometry(0.0)
        np.testing.assert_allclose(np.linalg.norm(np_), 1.0, rtol=1e-12)
        lp, lg = fl.rotation_radii(0.0)
        np.testing.assert_allclose(lp[2], rpm * np.cos(alpha) * np.cos(beta), rtol=1e-10)
        np.testing.assert_allclose(lg[2], rgm * np.cos(alpha) * np.cos(beta), rtol=1e-10)
        np.testing.assert_allclose(np.linalg.norm(rp[:2]), rpm, rtol=1e-10)  # mean radius in Sp
        np.testing.assert_allclose(np.linalg.norm(rg[:2]), rgm, rtol=1e-10)
    # the drive and coast forces differ in their axial thrust on the pinion
    assert abs(float(m.drive.geometry(0.0)[0][2] - m.coast.geometry(0.0)[0][2])) > 1e-3


def test_delta_sign_and_forces_from_potential():
    m = spiral_bevel_mesh(damping=100.0)
    qp = jnp.zeros(6).at[5].set(1e-4)
    assert float(m.delta(qp, jnp.zeros(6), 0.0)) > 0  # positive pinion spin closes the drive flank
    qg = jnp.zeros(6).at[5].set(1e-4)
    assert float(m.delta(jnp.zeros(6), qg, 0.0)) > 0
    k = float(m.drive.stiffness[0])
    q = 10 * jnp.array([1e-6, -2e-6, 3e-6, 1e-5, -2e-5, 4e-4, 2e-6, 1e-6, -1e-6, 2e-5, 1e-5, 1e-4])
    assert float(m.delta(q[:6], q[6:], 0.0)) > float(m.backlash)  # in contact

    def V(q):
        d = m.delta(q[:6], q[6:], 0.0)
        return 0.5 * k * (d - m.backlash) ** 2

    fp, fg = m.generalised_forces(q[:6], jnp.zeros(6), q[6:], jnp.zeros(6), 0.0, 0.0)
    np.testing.assert_allclose(jnp.concatenate([fp, fg]), -jax.grad(V)(q), rtol=1e-10)


def _mesh_with_variation():
    base = spiral_bevel_mesh(damping=800.0, backlash=40e-6)
    fl = base.drive
    k = jnp.array([5.7e7, -2e6, 1e6])
    r_p = jnp.concatenate([fl.r_p, jnp.zeros((3, 2))], axis=1).at[0, 1].set(5e-4)
    drive = MeshFlank(k, fl.damping, jnp.array([0.0, 0.0, -2e-6]), fl.n_p, r_p, fl.n_g, fl.r_g)
    return MeshModel(drive, base.coast, base.backlash, base.n_teeth_pinion)


def _mean_flank(fl):
    return MeshFlank(fl.stiffness[:1], fl.damping[:1], 0.0, fl.n_p[:, :1], fl.r_p[:, :1], fl.n_g[:, :1], fl.r_g[:, :1])


def _mesh_mode(M, K):
    w2 = np.linalg.eigvals(np.linalg.solve(np.asarray(M), np.asarray(K))).real
    return np.sort(w2[(w2 > 1.0) & (w2 < 1e12)])[0]  # drop the rigid spin mode and the supports


def test_reduction_same_frequency_and_static_deflection():
    mesh = _mesh_with_variation()
    Ip, Ig, Tp = 0.038, 0.78, 300.0
    masses, inertias = (22.0, 68.4), ((0.34, 0.34, Ip), (0.61, 0.61, Ig))
    pair = reduce_to_torsional(mesh, Ip=Ip, Ig=Ig, Tp=Tp)
    # at a phase: the 12-DOF mesh mode on near-rigid supports is k(φ)(λpz²/Ip + λgz²/Ig)
    phi = np.pi / 2
    lp, lg = [float(v[2]) for v in mesh.drive.rotation_radii(phi)]
    k_phi = float(mesh.drive.stiffness @ jnp.array([1.0, 0.0, 1.0]))  # cos(π/2) = 0, sin = 1
    M, K = rigid_support_matrices(mesh, masses, inertias, phase=phi)
    np.testing.assert_allclose(_mesh_mode(M, K), k_phi * (lp**2 / Ip + lg**2 / Ig), rtol=1e-6)
    # the pair's normalised λ series times its mean (the scale) reproduce the spatial λ_z
    lam_pd1 = float(spin_radius_series(mesh.drive, "p").mean)
    np.testing.assert_allclose(float(pair.lam_pd(phi)) * lam_pd1, lp, rtol=1e-6)
    # mean parameters: the pair's ωn is the spatial model's linear natural frequency
    mean = MeshModel(_mean_flank(mesh.drive), mesh.coast, mesh.backlash)
    M0, K0 = rigid_support_matrices(mean, masses, inertias)
    np.testing.assert_allclose(np.sqrt(_mesh_mode(M0, K0)), float(pair.scales.omega_n), rtol=1e-6)
    # static deflection: spatial linear solve (rigid supports, mean parameters) vs reference_state
    hp, hg = [np.asarray(v) for v in mean.drive.h_vectors(0.0)]
    F = np.zeros(12)
    F[5], F[11] = Tp, hg[5] / hp[5] * Tp  # the pair's default Tg = (λg/λp) Tp
    q, *_ = np.linalg.lstsq(np.asarray(K0), F, rcond=None)  # rigid spin mode: consistent loads
    delta = hp @ q[:6] + hg @ q[6:]
    b = float(mesh.backlash)
    np.testing.assert_allclose(delta + b, float(pair.reference_state()[0]) * b, rtol=1e-6)
