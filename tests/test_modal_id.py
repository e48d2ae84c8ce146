"""Modal identification from FRFs (section 6.3): UMPA poles, LSFD and eFRF scaling, bad input."""

import numpy as np
import pytest

import hypoidjax as hj
from hypoidjax._components import housing as hs
from hypoidjax._components.modal_id import (
    efrf_sdof,
    frf_error,
    identify_modes,
    lsfd_residues,
    receptance,
    umpa_first_order,
)


FREQS = np.arange(5.0, 2600.0, 5.0)


@pytest.fixture(scope="module")
def measurement():
    M, C, K, T, inputs = hs.table_6_2_example()
    H = receptance(M, C, K, FREQS, T, inputs)
    return dict(M=M, C=C, K=K, T=T, inputs=inputs, H=H)


def _noisy(H, level, seed=0):
    rng = np.random.default_rng(seed)
    return H * (1 + level * (rng.standard_normal(H.shape) + 1j * rng.standard_normal(H.shape)) / np.sqrt(2))


def _aligned(phi, ref):
    return phi * np.sign(np.sum(phi * ref, axis=0))


TRUE_HZ = 1500.0 * np.arange(1, 11) / (2 * np.pi)


def test_receptance_matches_modal_sum(measurement):
    # Independent closed form: grounded oscillators, H = T diag(1/(k - ω² + jωc)) T_inᵀ.
    m = measurement
    w = 2 * np.pi * FREQS
    k, c = np.diag(np.asarray(m["K"])), np.diag(np.asarray(m["C"]))
    ref = np.einsum("or,kr,ir->koi", m["T"], 1 / (k - w[:, None] ** 2 + 1j * w[:, None] * c), m["T"][list(m["inputs"])])
    assert np.allclose(m["H"], ref, rtol=1e-12, atol=0)


@pytest.mark.parametrize("normalisation", ["a1", "a0"])
def test_umpa_exact_on_noise_free_data(measurement, normalisation):
    lam, _ = umpa_first_order(FREQS, measurement["H"], 20, normalisation)
    lam = np.sort_complex(lam[lam.imag > 0])
    true = np.sort_complex(-0.05 * 1500 * np.arange(1, 11) + 1j * 1500 * np.arange(1, 11) * np.sqrt(1 - 0.05**2))
    assert np.allclose(lam, true, rtol=1e-8)


def test_umpa_needs_pseudo_responses_for_real_modes(measurement):
    # Real normal modes span only 10 response directions: without jωH a first-order model
    # cannot hold the 20 poles, and the identified ones are wrong.
    lam, _ = umpa_first_order(FREQS, measurement["H"], 20, augment=False)
    lam = lam[lam.imag > 0]
    assert lam.size < 10 or not np.allclose(np.sort(np.abs(lam)), 1500 * np.arange(1, 11), rtol=1e-3)


@pytest.mark.parametrize("residues", ["lsfd", "efrf"])
def test_identify_noise_free(measurement, residues):
    m = measurement
    idn = identify_modes(FREQS, m["H"], 10, m["inputs"], max_order=20, residues=residues)
    model = idn.model
    assert np.allclose(np.asarray(model.frequencies_hz), TRUE_HZ, rtol=1e-6)
    assert np.allclose(np.asarray(model.zeta), 0.05, atol=1e-6)
    # Unit masses: the mass-normalised shapes at the measured DOFs are the columns of T.
    phi = _aligned(np.asarray(model.shapes), m["T"])
    assert np.allclose(phi, m["T"], atol=1e-5 * np.abs(m["T"]).max())
    assert frf_error(m["H"], model.frf(FREQS)) < 1e-5
    assert idn.complexity.max() < 1e-6


def test_identify_with_one_percent_noise(measurement):
    m = measurement
    H = _noisy(m["H"], 0.01)
    idn = identify_modes(FREQS, H, 10, m["inputs"], max_order=30, residues="efrf")
    f = np.asarray(idn.model.frequencies_hz)
    assert np.allclose(f, TRUE_HZ, rtol=5e-3)
    assert np.allclose(np.asarray(idn.model.zeta), 0.05, rtol=0.05)
    phi = _aligned(np.asarray(idn.model.shapes), m["T"])
    err = np.linalg.norm(phi - m["T"], axis=0) / np.linalg.norm(m["T"], axis=0)
    assert err.max() < 0.05
    # The fit is far closer to the truth than the noise.
    assert frf_error(m["H"], idn.model.frf(FREQS)) < frf_error(m["H"], H)


def test_lsfd_residues_closed_form(measurement):
    # Proportional damping: R_r = φ_r φ_r,inᵀ / (2 j ω_d).
    m = measurement
    wn = 1500.0 * np.arange(1, 11)
    lam = -0.05 * wn + 1j * wn * np.sqrt(1 - 0.05**2)
    R, UR, LR = lsfd_residues(FREQS, m["H"], lam)
    T = m["T"]
    ref = np.einsum("or,ir,r->roi", T, T[list(m["inputs"])], 1 / (2j * lam.imag))
    assert np.allclose(R, ref, atol=1e-9 * np.abs(ref).max())
    assert np.abs(UR).max() < 1e-9 * np.abs(m["H"]).max()


def test_efrf_sdof_recovers_pole_and_scaling(measurement):
    m = measurement
    T = m["T"]
    psi = T / np.linalg.norm(T, axis=0)
    eH, lam, S = efrf_sdof(FREQS, m["H"], psi, m["inputs"], 5)
    wn = 1500.0 * 6
    assert abs(lam - (-0.05 * wn + 1j * wn * np.sqrt(1 - 0.0025))) < 1e-6 * wn
    # R = S ψ ψ_inᵀ = φ φ_inᵀ / (2 j ω_d), φ = T[:, 5].
    assert np.isclose(S, np.linalg.norm(T[:, 5]) ** 2 / (2j * lam.imag), rtol=1e-6)


def test_modal_model_frf_equals_direct_receptance(measurement):
    m = measurement
    model = hj.ModalModel(1500.0 * np.arange(1, 11), np.full(10, 0.05), m["T"], m["inputs"])
    assert frf_error(m["H"], model.frf(FREQS)) < 1e-12


def test_bad_input_refused(measurement):
    m = measurement
    H = m["H"]
    with pytest.raises(ValueError, match="freqs_hz"):
        identify_modes(FREQS[::-1], H, 10, m["inputs"])
    with pytest.raises(ValueError, match="freqs_hz"):
        identify_modes(np.r_[FREQS[:-1], FREQS[-3]], H, 10, m["inputs"])
    with pytest.raises(ValueError, match=r"identify_modes\(H=...\)"):
        identify_modes(FREQS[:-1], H, 10, m["inputs"])
    with pytest.raises(ValueError, match="n_modes"):
        identify_modes(FREQS, H, 0, m["inputs"])
    with pytest.raises(ValueError, match="n_modes"):  # more than a first-order model can hold
        identify_modes(FREQS, H, 43, m["inputs"])
    with pytest.raises(ValueError, match="input_dofs"):
        identify_modes(FREQS, H, 10, (0, 1))
    with pytest.raises(ValueError, match="input_dofs"):
        identify_modes(FREQS, H, 10, (0, 1, 99))
    with pytest.raises(ValueError, match="ModalModel\\(zeta=...\\)"):
        hj.ModalModel(np.ones(2), np.array([0.05, -0.01]), np.ones((3, 2)))
    with pytest.raises(ValueError, match="ModalModel\\(omega=...\\)"):
        hj.ModalModel(np.array([1.0, -2.0]), np.zeros(2), np.ones((3, 2)))
    with pytest.raises(ValueError, match="ModalModel\\(shapes=...\\)"):
        hj.ModalModel(np.ones(2), np.zeros(2), np.ones((3, 3)))
