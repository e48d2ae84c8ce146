"""Beam element and assembly against closed forms (deflections, frequencies, sign conventions)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import hypoidjax  # noqa: F401  (x64)
from hypoidjax._components.beam import (
    BeamModel,
    BeamSection,
    solid_section,
    timoshenko_beam_element,
    tube_section,
    uniform_beam,
)


E, NU, RHO = 210e9, 0.3, 7850.0
G = E / (2 * (1 + NU))
UX, UY, UZ, TX, TY, TZ = range(6)


def clamped(beam, node=0):
    return list(beam.node_dofs(node))


def test_element_symmetric_and_rigid_body_modes():
    sec = solid_section(0.02)
    K, M = timoshenko_beam_element(0.3, E, G, RHO, *sec)
    np.testing.assert_allclose(K, K.T, atol=1e-6 * float(jnp.abs(K).max()))
    np.testing.assert_allclose(M, M.T, atol=1e-12)
    assert np.all(np.linalg.eigvalsh(np.asarray(M)) > 0)
    # six rigid-body modes: translations and small rotations about the element's first node
    L = 0.3
    rb = []
    for d in range(3):
        v = np.zeros(12)
        v[[d, d + 6]] = 1.0
        rb.append(v)
    # rotation θy about node 1: ux = +θy z at node 2 (dux/dz = +θy)
    v = np.zeros(12)
    v[[TY, 6 + TY]] = 1.0
    v[6 + UX] = L
    rb.append(v)
    # rotation θx: uy = -θx z
    v = np.zeros(12)
    v[[TX, 6 + TX]] = 1.0
    v[6 + UY] = -L
    rb.append(v)
    v = np.zeros(12)
    v[[TZ, 6 + TZ]] = 1.0
    rb.append(v)
    for v in rb:
        np.testing.assert_allclose(K @ v, 0.0, atol=1e-6 * float(jnp.abs(K).max()))
    # the wrong sign is not a rigid-body mode
    v = np.zeros(12)
    v[[TY, 6 + TY]] = 1.0
    v[6 + UX] = -L
    assert np.linalg.norm(K @ v) > 1e-3 * float(jnp.abs(K).max())
    # consistent mass: total translational mass in each direction is ρAL
    for d in range(3):
        u = np.zeros(12)
        u[[d, d + 6]] = 1.0
        np.testing.assert_allclose(u @ M @ u, RHO * sec.area * L, rtol=1e-12)


@pytest.mark.parametrize("timoshenko", [False, True])
def test_cantilever_tip_load(timoshenko):
    L, P = 0.5, 1000.0
    sec = solid_section(0.03)
    beam = uniform_beam(L, sec, 8, euler_bernoulli=not timoshenko)
    shear = P * L / (sec.shear_factor * G * sec.area) if timoshenko else 0.0
    bend = P * L**3 / (3 * E * sec.Iy)
    for ddof, rdof, sign in ((UX, TY, 1.0), (UY, TX, -1.0)):
        f = np.zeros(beam.ndof)
        f[beam.dof(8, ddof)] = P
        x = beam.static_deflection(f, clamped(beam))
        np.testing.assert_allclose(x[beam.dof(8, ddof)], bend + shear, rtol=1e-10)
        # tip slope PL²/2EI with the plane's sign convention
        np.testing.assert_allclose(x[beam.dof(8, rdof)], sign * P * L**2 / (2 * E * sec.Iy), rtol=1e-10)


def test_axial_and_torsion():
    L = 0.7
    sec = tube_section(0.03, 0.004)
    beam = uniform_beam(L, sec, 5)
    f = np.zeros(beam.ndof)
    f[beam.dof(5, UZ)] = 2e4
    f[beam.dof(5, TZ)] = 300.0
    x = beam.static_deflection(f, clamped(beam))
    np.testing.assert_allclose(x[beam.dof(5, UZ)], 2e4 * L / (E * sec.area), rtol=1e-12)
    np.testing.assert_allclose(x[beam.dof(5, TZ)], 300.0 * L / (G * sec.J), rtol=1e-12)


@pytest.mark.parametrize("timoshenko", [False, True])
def test_simply_supported_midspan(timoshenko):
    L, P, n = 1.2, 500.0, 8
    sec = solid_section(0.04)
    beam = uniform_beam(L, sec, n, euler_bernoulli=not timoshenko)
    fixed = [beam.dof(0, UX), beam.dof(0, UY), beam.dof(0, UZ), beam.dof(0, TZ), beam.dof(n, UX), beam.dof(n, UY)]
    f = np.zeros(beam.ndof)
    f[beam.dof(n // 2, UX)] = P
    x = beam.static_deflection(f, fixed)
    shear = P * L / (4 * sec.shear_factor * G * sec.area) if timoshenko else 0.0
    np.testing.assert_allclose(x[beam.dof(n // 2, UX)], P * L**3 / (48 * E * sec.Iy) + shear, rtol=1e-10)


def test_euler_bernoulli_limit():
    """Slender beam: Timoshenko → EB; stubby beam: they differ by the shear term."""
    sec = solid_section(0.01)
    for L, close in ((2.0, True), (0.05, False)):
        tip = []
        for eb in (True, False):
            beam = uniform_beam(L, sec, 4, euler_bernoulli=eb)
            f = np.zeros(beam.ndof)
            f[beam.dof(4, UX)] = 1.0
            tip.append(float(beam.static_deflection(f, clamped(beam))[beam.dof(4, UX)]))
        rel = abs(tip[1] - tip[0]) / tip[0]
        assert (rel < 1e-4) if close else (rel > 1e-2)


def test_bending_frequencies_closed_form():
    L = 1.0
    sec = solid_section(0.01)
    beam = uniform_beam(L, sec, 40, euler_bernoulli=True)
    scale = np.sqrt(E * float(sec.Iy) / (RHO * float(sec.area) * L**4))
    # free-free: 6 rigid modes, then the first bending pair (two planes) β1 L = 4.73004
    w = np.asarray(beam.natural_frequencies())
    np.testing.assert_allclose(w[:6], 0.0, atol=1e-3 * scale)
    for bl in (4.730040745, 7.853204624):
        np.testing.assert_allclose(np.min(np.abs(w - bl**2 * scale)) / (bl**2 * scale), 0, atol=1e-5)
    # pinned-pinned: ω_n = (nπ)² sqrt(EI/ρAL⁴)
    fixed = [beam.dof(0, d) for d in (UX, UY, UZ, TZ)] + [beam.dof(40, UX), beam.dof(40, UY)]
    w = np.asarray(beam.natural_frequencies(fixed))
    for n in (1, 2, 3):
        ref = (n * np.pi) ** 2 * scale
        np.testing.assert_allclose(np.min(np.abs(w - ref)) / ref, 0, atol=1e-5)


def test_stepped_and_differentiable():
    sec = BeamSection(*[jnp.stack([a, b]) for a, b in zip(solid_section(0.02), solid_section(0.03))])
    beam = BeamModel(jnp.array([0.0, 0.2, 0.5]), sec)
    K, M = beam.assemble()
    assert K.shape == (18, 18)
    # stepped cantilever tip deflection, EB + shear, from the two segments in series
    f = np.zeros(18)
    f[beam.dof(2, UX)] = 1.0
    tip = beam.static_deflection(f, clamped(beam))[beam.dof(2, UX)]
    assert tip > 0

    def d_tip(E_):
        b = BeamModel(beam.nodes, sec, E=E_)
        return b.static_deflection(f, clamped(b))[b.dof(2, UX)]

    g = jax.grad(d_tip)(210e9)
    np.testing.assert_allclose(g, -tip / 210e9, rtol=1e-8)  # G = E/2(1+ν): every stiffness ∝ E


def test_bad_input():
    sec = solid_section(0.02)
    with pytest.raises(ValueError, match="nodes"):
        BeamModel(jnp.array([0.0, 0.1, 0.1]), sec)
    with pytest.raises(ValueError, match="radius"):
        solid_section(-0.01)
    with pytest.raises(ValueError, match="wall_thickness"):
        tube_section(0.01, 0.02)
    with pytest.raises(ValueError, match="node"):
        uniform_beam(1.0, sec, 2).dof(5, 0)
    with pytest.raises(ValueError, match="section.area"):
        BeamModel(jnp.array([0.0, 0.1, 0.2]), BeamSection(*[jnp.ones(3)] * 5))
