"""Rolling-element bearing (Lim and Singh 1990): Jacobian, symmetry, periodicity, closed forms."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import hypoidjax  # noqa: F401  (x64)
from hypoidjax._components.bearing import (
    RollingBearing,
    iso_line_contact_constant,
    table_bearing,
)


@pytest.fixture(scope="module")
def loaded():
    b = table_bearing(1)
    d, res = b.operating_point(2500.0, 5300.0)
    return b, d, res


def test_iso_constant_units():
    # 35948 L^(8/9) N/mm^(10/9) with L in mm, converted to SI
    L = 0.04
    si = float(iso_line_contact_constant(L))
    mm = 35948 * (L * 1e3) ** (8 / 9)
    np.testing.assert_allclose(si, mm * 1e3 ** (10 / 9), rtol=1e-4)


def test_pure_axial_closed_form():
    b = table_bearing(2)
    d, res = b.operating_point(2500.0)
    assert float(res) < 1e-10
    n, z, a = 10 / 9, 21, 0.32
    q = 2500.0 / (z * np.sin(a))
    np.testing.assert_allclose(d[2], (q / float(b.stiffness_constant)) ** (1 / n) / np.sin(a), rtol=1e-10)
    K = np.asarray(b.stiffness(d))
    kn = n * float(b.stiffness_constant) ** (1 / n) * q ** (1 - 1 / n)  # dQ/dδ per element
    np.testing.assert_allclose(K[0, 0], kn * np.cos(a) ** 2 * z / 2, rtol=1e-10)
    np.testing.assert_allclose(K[2, 2], kn * np.sin(a) ** 2 * z, rtol=1e-10)
    np.testing.assert_allclose(K[0, 0], K[1, 1], rtol=1e-10)
    # pure axial load: stiffness independent of the cage angle for Z >= 3
    np.testing.assert_allclose(b.stiffness(d, 0.1), K, rtol=1e-9, atol=1e-3)


def test_jacobian_against_finite_differences(loaded):
    b, d, res = loaded
    assert float(res) < 1e-10
    d = d.at[3].set(1e-5).at[4].set(-2e-5)
    K = np.asarray(b.stiffness(d, 0.05))
    h = np.array([1e-10, 1e-10, 1e-10, 1e-8, 1e-8])
    fd = np.stack(
        [
            (b.load(d + h[i] * np.eye(5)[i], 0.05) - b.load(d - h[i] * np.eye(5)[i], 0.05)) / (2 * h[i])
            for i in range(5)
        ],
        axis=1,
    )
    np.testing.assert_allclose(K, fd, rtol=1e-5, atol=1e-6 * np.abs(K).max())


def test_symmetric_gradient_of_potential_and_rank(loaded):
    b, d, _ = loaded
    K = np.asarray(b.stiffness(d, 0.2))
    np.testing.assert_allclose(K, K.T, rtol=1e-9, atol=1e-9 * np.abs(K).max())
    np.testing.assert_allclose(b.load(d, 0.2), jax.grad(b.potential)(d, 0.2), rtol=1e-10, atol=1e-8)
    # fixed contact angle: moments follow the radial forces through the pressure centre
    f = np.asarray(b.load(d, 0.2))
    t = float(b.pitch_radius * jnp.tan(b.contact_angle))
    np.testing.assert_allclose([f[3], f[4]], [t * f[1], -t * f[0]], rtol=1e-10, atol=1e-9)
    assert np.linalg.matrix_rank(K, tol=1e-9 * np.abs(K).max()) == 3
    # a ball bearing's contact angle varies, so it has full rank
    ball = RollingBearing(12, 0.03, 0.4, 1e10, kind="ball", curvature_distance=4e-4)
    db = jnp.array([2e-6, 0.0, 1e-5, 0.0, 1e-5])
    assert np.linalg.matrix_rank(np.asarray(ball.stiffness(db))) == 5


def test_periodic_in_orbit_angle(loaded):
    b, d, _ = loaded
    pitch = 2 * np.pi / b.n_elements
    phi, Ks = b.stiffness_over_pass(d, 9)
    np.testing.assert_allclose(Ks[0], Ks[-1], rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(b.stiffness(d, 0.03), b.stiffness(d, 0.03 + 3 * pitch), rtol=1e-9, atol=1e-6)
    k = np.asarray(Ks[:, 0, 0])
    assert k.max() - k.min() > 1e-4 * k.mean()  # radial load makes it vary
    # mirror symmetry ψ → -ψ: Fy-related couplings change sign, kxx is even in the cage angle
    np.testing.assert_allclose(b.stiffness(d, 0.07)[0, 0], b.stiffness(d, -0.07)[0, 0], rtol=1e-10)


def test_orientation_mirror(loaded):
    b, d, _ = loaded
    m = table_bearing(1, orientation=-1)
    T = np.diag([1.0, 1.0, -1.0, -1.0, -1.0])
    np.testing.assert_allclose(m.stiffness(T @ d), T @ np.asarray(b.stiffness(d)) @ T, rtol=1e-10, atol=1e-3)
    dm, res = m.operating_point(2500.0, 5300.0)
    np.testing.assert_allclose(dm, T @ d, rtol=1e-9, atol=1e-15)


def test_orbit_kinematics():
    b = table_bearing(1)
    ratio = 0.5 * (1 - float(b.element_radius / b.pitch_radius) * np.cos(0.237))
    psi = b.orbit_angles_at(0.01, 100.0)
    np.testing.assert_allclose(psi[0], ratio * 100.0 * 0.01, rtol=1e-12)
    np.testing.assert_allclose(np.diff(psi), 2 * np.pi / 17, rtol=1e-12)
    T = float(b.roller_pass_period(100.0))
    np.testing.assert_allclose(b.orbit_angles_at(T, 100.0)[0], 2 * np.pi / 17, rtol=1e-12)


def test_bad_input():
    with pytest.raises(ValueError, match="n_elements"):
        RollingBearing(2, 0.05, 0.2, 1e9)
    with pytest.raises(ValueError, match="contact_angle"):
        RollingBearing(10, 0.05, 1.7, 1e9)
    with pytest.raises(ValueError, match="contact_angle"):
        RollingBearing(10, 0.05, 0.0, 1e9)
    with pytest.raises(ValueError, match="pitch_radius"):
        RollingBearing(10, -0.05, 0.2, 1e9)
    with pytest.raises(ValueError, match="roller_length"):
        RollingBearing.tapered_roller(10, 0.05, 0.2, 0.0)
    with pytest.raises(ValueError, match="stiffness_constant"):
        RollingBearing(10, 0.05, 0.2, float("nan"))
