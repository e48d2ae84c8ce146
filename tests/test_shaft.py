"""Shaft-bearing assembly: eq 5.6 vs Guyan condensation, closed-form overhung beam, spin handling."""

import jax.numpy as jnp
import numpy as np
import pytest

import hypoidjax  # noqa: F401  (x64)
from hypoidjax._components.beam import BeamModel, solid_section
from hypoidjax._components.shaft import ShaftBearingAssembly, shaft_assembly_example


E = 210e9


@pytest.fixture(scope="module")
def pinion():
    return shaft_assembly_example("pinion", "5.1", radial_to_axial=2.18, length_factor=0.62)


def test_unit_loads_equal_guyan_and_spin_row(pinion):
    ca = pinion.cage_angles(0.13)
    a = np.asarray(pinion.support_stiffness(ca, "unit_loads"))
    b = np.asarray(pinion.support_stiffness(ca, "guyan"))
    np.testing.assert_allclose(a, b, rtol=1e-8, atol=1e-8 * np.abs(a).max())
    np.testing.assert_allclose(a[5], 0.0)
    np.testing.assert_allclose(a[:, 5], 0.0)
    assert np.all(np.linalg.eigvalsh(a[:5, :5]) > 0)
    # torsion really is decoupled: the θz rows of the full model touch only θz columns
    K = np.asarray(pinion.stiffness(ca))
    spin = np.arange(5, K.shape[0], 6)
    other = np.setdiff1d(np.arange(K.shape[0]), spin)
    assert np.abs(K[np.ix_(spin, other)]).max() == 0.0


def test_overhung_beam_closed_form():
    """Rigid pin supports at a and a+L, load P at the free end: δ = P a² (a+L) / (3EI)."""
    a, L, r = 0.05, 0.2, 0.02
    nodes = np.concatenate([np.linspace(0, a, 5), a + np.linspace(0, L, 9)[1:]])
    sec = solid_section(r)
    shaft = BeamModel(nodes, sec, euler_bernoulli=True)
    bearings = (shaft_assembly_example().bearings[0],) * 2
    asm = ShaftBearingAssembly(shaft, bearings, (4, 12), 0, jnp.zeros((2, 5)))
    kpin = 1e16
    pins = jnp.stack([jnp.diag(jnp.array([kpin, kpin, kpin, 0, 0, 0.0]))] * 2)
    K = np.asarray(asm.support_stiffness(bearing_matrices=pins))
    flex = np.linalg.inv(K[:5, :5])
    EI = E * float(sec.Iy)
    np.testing.assert_allclose(flex[0, 0], a**2 * (a + L) / (3 * EI), rtol=1e-6)
    np.testing.assert_allclose(flex[1, 1], a**2 * (a + L) / (3 * EI), rtol=1e-6)
    # tip slope under unit end moment: (L/3 + a) / EI, sign by the plane's convention
    np.testing.assert_allclose(flex[4, 4], (L / 3 + a) / EI, rtol=1e-6)
    np.testing.assert_allclose(flex[0, 4], -a * (2 * L + 3 * a) / (6 * EI), rtol=1e-6)
    # axial: two rigid axial springs → only the shaft's axial flexibility up to the first pin
    np.testing.assert_allclose(flex[2, 2], a / (E * float(sec.area)), rtol=1e-4)


def test_varies_over_roller_pass_and_periodic(pinion):
    phi, Ks = pinion.support_over_pass(5)
    k = np.asarray(Ks)
    assert k.shape == (5, 6, 6)
    assert np.ptp(k[:, 0, 0]) > 1e-5 * k[:, 0, 0].mean()
    # the near bearing (index 0) is periodic over its own roller pass; the other bearing is not
    # in phase, so compare the near bearing's own matrix
    b = pinion.bearings[0]
    np.testing.assert_allclose(
        pinion.bearing_matrices(pinion.cage_angles(phi[-1]))[0],
        pinion.bearing_matrices(pinion.cage_angles(phi[0]))[0],
        rtol=1e-8,
        atol=1e-3,
    )
    assert b.n_elements == 17


def test_presets_and_bad_input():
    K = np.asarray(shaft_assembly_example("gear", "6.1", elements_per_span=2).support_stiffness())
    assert np.all(np.isfinite(K)) and K[0, 0] > 0
    asm = shaft_assembly_example(elements_per_span=2)
    with pytest.raises(ValueError, match="reference_node"):
        ShaftBearingAssembly(asm.shaft, asm.bearings, asm.bearing_nodes, 99, asm.bearing_displacements)
    with pytest.raises(ValueError, match="bearing_nodes"):
        ShaftBearingAssembly(asm.shaft, asm.bearings, (1,), 0, asm.bearing_displacements)
    with pytest.raises(ValueError, match="body"):
        shaft_assembly_example("wheel")
