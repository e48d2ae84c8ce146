"""Propeller shaft (Table 7.1) on the shared beam element, its CMS reduction and the U-joint."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import hypoidjax as hj
from hypoidjax._components.propshaft import BOUNDARY_CONDITIONS, TEXT_FIFTH_BENDING_HZ


def _uniform(**kw):
    return hj.Propshaft([1.2], [0.03], [0.002], **kw)


def _eb_props(ro, t, E=210e9, rho=7850.0):
    ri = ro - t
    A, I = np.pi * (ro**2 - ri**2), np.pi * (ro**4 - ri**4) / 4
    return np.sqrt(E * I / (rho * A))


@pytest.mark.parametrize(
    "boundary, beta_l",
    [
        ("pinned-pinned", np.pi * np.arange(1, 6)),
        ("free-free", np.array([4.7300408, 7.8532046, 10.9956078, 14.1371655, 17.2787596])),
        ("fixed-free", np.array([1.8751041, 4.6940911, 7.8547574, 10.9955407, 14.1371684])),
        ("fixed-pinned", np.array([3.9266023, 7.0685828, 10.2101761, 13.3517688, 16.4933614])),
        ("pinned-free", np.array([3.9266023, 7.0685828, 10.2101761, 13.3517688, 16.4933614])),
    ],
)
def test_euler_bernoulli_closed_forms(boundary, beta_l):
    shaft = _uniform(euler_bernoulli=True, elements_per_section=16)
    f = np.asarray(shaft.bending_frequencies(boundary))
    L = 1.2
    ref = beta_l**2 / L**2 * _eb_props(0.03, 0.002) / (2 * np.pi)
    assert np.allclose(f, ref, rtol=1e-3)


def test_planes_identical_and_timoshenko_lower():
    shaft = hj.table_7_1_propshaft(elements_per_section=6)
    t_xz = np.asarray(shaft.bending_frequencies("free-free", plane="xz"))
    t_yz = np.asarray(shaft.bending_frequencies("free-free", plane="yz"))
    assert np.allclose(t_xz, t_yz, rtol=1e-10)
    eb = np.asarray(
        hj.table_7_1_propshaft(elements_per_section=6, euler_bernoulli=True).bending_frequencies("free-free")
    )
    assert np.all(t_xz < eb)
    # Shear matters more for the higher modes (shorter wavelengths).
    assert np.all(np.diff(eb / t_xz) > 0)


def test_table_7_1_fifth_bending_reading():
    # Mean-radius reading, Euler-Bernoulli, free-free: within 0.5 % of the text's 3455 Hz;
    # the outer-radius reading is lower (smaller I/A).
    mean = hj.table_7_1_propshaft(radius_reading="mean", euler_bernoulli=True, elements_per_section=6)
    outer = hj.table_7_1_propshaft(radius_reading="outer", euler_bernoulli=True, elements_per_section=6)
    f5_mean = float(mean.bending_frequencies("free-free")[4])
    f5_outer = float(outer.bending_frequencies("free-free")[4])
    assert abs(f5_mean / TEXT_FIFTH_BENDING_HZ - 1) < 5e-3
    assert f5_outer < f5_mean


def test_craig_bampton_of_shaft_converges():
    shaft = hj.table_7_1_propshaft(elements_per_section=6)
    full = np.asarray(shaft.bending_frequencies("free-free", n_modes=3))
    prev = np.inf
    for k in (8, 16):
        cb = shaft.craig_bampton(k, zeta=0.02)
        w = np.sort(np.asarray(cb.natural_frequencies()))
        # Four rigid-body modes (two per plane), then pairs of equal bending frequencies.
        assert np.all(w[:4] < 1e-3 * w[4])
        f = w[4::2][:3] / (2 * np.pi)
        err = np.abs(f / full - 1).max()
        assert err < prev
        prev = err
    assert prev < 2e-3
    exact = shaft.craig_bampton(cb.transform.shape[0] - 4)
    f_all = np.sort(np.asarray(exact.natural_frequencies()))[4::2][:3] / (2 * np.pi)
    assert np.allclose(f_all, full, rtol=1e-9)
    assert cb.interface_dofs == tuple(range(cb.transform.shape[0] - 4, cb.transform.shape[0]))


def test_interface_to_pinion_frame_is_the_rotation():
    R = hj.PINION_FROM_SHAFT
    assert np.allclose(R.T @ R, np.eye(3)) and np.isclose(np.linalg.det(R), 1.0)
    # The shaft axis (local z, far end -> pinion) points along the pinion's +y: the shaft
    # lies on the pinion's negative y side.
    assert np.allclose(R @ [0, 0, 1], [0, 1, 0])
    xb = np.array([1.0, 2.0, 3.0, 4.0])  # ux, uy, θx, θy (shaft frame)
    u = R @ [xb[0], xb[1], 0.0]
    th = R @ [xb[2], xb[3], 0.0]
    assert np.allclose(hj.shaft_interface_to_pinion(xb), [u[0], u[2], th[0], th[2]])


def _joint():
    return hj.UniversalJoint(kx=2e7, kz=3e7, cx=100.0, cz=150.0, L=0.1)


def test_joint_geometry_from_small_rotation():
    uj = _joint()
    rng = np.random.default_rng(0)
    q = rng.normal(size=6) * 1e-6
    # Exact: the point (0, -L, 0) rigidly moved by (u, θ), first order in θ.
    rJ = np.array([0.0, -0.1, 0.0])
    moved = q[:3] + np.cross(q[3:], rJ)
    assert np.allclose(uj.joint_point(q), moved[[0, 2]], rtol=1e-12)


def test_joint_forces_moments_and_energy():
    uj = _joint()
    rng = np.random.default_rng(1)
    x = jnp.asarray(rng.normal(size=8) * 1e-4)
    Fs, Qp = uj.forces(x[:2], x[2:])
    # Moments are r_J × F of the joint force on the pinion.
    F3 = jnp.array([Qp[0], 0.0, Qp[2]])
    assert np.allclose(jnp.cross(jnp.array([0.0, -0.1, 0.0]), F3), Qp[3:], rtol=1e-12)
    assert np.allclose(Qp[np.array([1, 4])], 0.0)
    # Action-reaction: the shaft receives minus the joint force.
    assert np.allclose(Fs, -Qp[np.array([0, 2])])
    # Forces are minus the gradient of the potential (autodiff and finite differences).
    V = lambda y: uj.potential(y[:2], y[2:])
    g = jax.grad(V)(x)
    assert np.allclose(-g, jnp.concatenate([Fs, Qp]), rtol=1e-12)
    e = jnp.zeros(8).at[7].set(1e-7)
    assert np.isclose((V(x + e) - V(x - e)) / 2e-7, g[7], rtol=1e-6)
    # K: symmetric, positive semi-definite, V = ½ xᵀ K x; two positive eigenvalues.
    K, C = uj.matrices()
    assert np.allclose(K, K.T) and np.allclose(C, C.T)
    assert np.isclose(0.5 * x @ K @ x, V(x), rtol=1e-12)
    ev = np.linalg.eigvalsh(np.asarray(K))
    assert np.all(ev > -1e-6 * ev.max()) and np.sum(ev > 1e-6 * ev.max()) == 2
    # A rigid translation of shaft end and pinion together stores no energy.
    assert np.isclose(V(jnp.array([1.0, 2.0, 1.0, 0.3, 2.0, 0.0, 0.0, 0.0])), 0.0)
    # Damping forces.
    _, Qd = uj.forces(jnp.zeros(2), jnp.zeros(6), jnp.array([1e-3, 0.0]), jnp.zeros(6))
    assert np.isclose(Qd[0], 100.0 * 1e-3) and np.isclose(Qd[5], 0.1 * 100.0 * 1e-3)


def test_bad_input_refused():
    with pytest.raises(ValueError, match=r"radii"):
        hj.Propshaft([0.4, 0.8], [0.025, -0.03], [0.0016, 0.0016], elements_per_section=2)
    with pytest.raises(ValueError, match=r"thicknesses"):
        hj.Propshaft([0.4, 0.8], [0.025, 0.03], [0.0, 0.0016], elements_per_section=2)
    with pytest.raises(ValueError, match=r"wall_thickness"):
        hj.Propshaft([0.4], [0.025], [0.03], elements_per_section=2)
    with pytest.raises(ValueError, match=r"lengths"):
        hj.Propshaft([0.0, 0.8], [0.025, 0.03], [0.0016, 0.0016], elements_per_section=2)
    with pytest.raises(ValueError, match=r"radii"):
        hj.Propshaft([0.4, 0.8], [0.025], [0.0016, 0.0016], elements_per_section=2)
    with pytest.raises(ValueError, match=r"radius_reading"):
        hj.table_7_1_propshaft(radius_reading="inner", elements_per_section=2)
    shaft = hj.table_7_1_propshaft(elements_per_section=2)
    with pytest.raises(ValueError, match="boundary"):
        shaft.bending_frequencies("clamped-free")
    with pytest.raises(ValueError, match=r"UniversalJoint\(cx=...\)"):
        hj.UniversalJoint(kx=1.0, kz=1.0, cx=-1.0, cz=0.0, L=0.1)
    with pytest.raises(ValueError, match=r"UniversalJoint\(L=...\)"):
        hj.UniversalJoint(kx=1.0, kz=1.0, cx=1.0, cz=0.0, L=0.0)
    assert set(BOUNDARY_CONDITIONS) == {"free-free", "pinned-pinned", "pinned-free", "fixed-free", "fixed-pinned"}


def test_study_ch7_propshaft_modes(tmp_path):
    from hypoidjax.studies import run_study

    s = run_study("ch7-propshaft-modes", tmp_path, quick=True)
    header = (tmp_path / "modes.csv").read_text().splitlines()[0]
    assert header.startswith("theory,radius,boundary,mode,freq_hz")
    assert len((tmp_path / "modes.csv").read_text().splitlines()) == 1 + 2 * 2 * 5 * 5
    assert s["closest_to_text"] == "euler-bernoulli/mean/free-free"
    assert abs(s["closest_rel_err"]) < 5e-3
    assert (tmp_path / "summary.json").exists() and (tmp_path / "cb_convergence.png").exists()
