"""Shared pieces of the chapter 5 rotor studies (not a study itself: the name starts with '_').

The condensed-HBM branch over mesh frequency and its folds and start states (ch5-mesh-bearing,
ch5-backlash-bearing); the design factors θ on the heavy-load rotor's leaves, fixed-Ω and peak
dynamic mesh force with their exact derivatives, and central differences to check them
(sensitivity-rotor, design-rotor).
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import hypoidjax as hj
from hypoidjax._fourier import basis, derivative_matrix
from hypoidjax._solvers.condensed import CondensedHarmonicBalance
from hypoidjax._solvers.observables import branch_statistics


PRESET = "ch5-heavy-ti"
"""The heavy-load rotor with roller-pass-averaged bearings: no contact loss below the peak."""

PEAK_CORNER_NOTE = (
    "the peak sits at a corner of the branch: dA/dΩ jumps from the left slope to the right slope "
    "(finite, opposite signs) instead of passing through zero, because the mesh loses contact there "
    "(dynamic mesh force comparable with the static one). The solution at the corner frequency is only "
    "one-sidedly differentiable in the parameters, so no peak derivative is reported"
)

#: The design factors θ, in order; each scales the leaves listed in `_leaves`.
FACTORS = (
    "input_shaft_stiffness",
    "output_shaft_stiffness",
    "mesh_damping",
    "structural_damping",
    "pinion_support_stiffness",
    "gear_support_stiffness",
)
_GROUP = (0, 1, 2, 2, 3, 4, 5)


def _component(rotor, name):
    return rotor.components[rotor.component_names.index(name)]


def _leaves(rotor):
    mesh = _component(rotor, "mesh").mesh
    return (
        _component(rotor, "input_shaft").stiffness_value,
        _component(rotor, "output_shaft").stiffness_value,
        mesh.drive.damping,
        mesh.coast.damping,
        _component(rotor, "structural_damping").C,
        _component(rotor, "pinion_support").matrix,
        _component(rotor, "gear_support").matrix,
    )


def scaled_rotor(rotor, theta):
    """`rotor` with the leaves of each factor in `FACTORS` multiplied by ``theta[k]`` (differentiable)."""
    theta = jnp.asarray(theta, float)
    if theta.shape != (len(FACTORS),):
        raise ValueError(f"`scaled_rotor(theta=...)`: expected shape ({len(FACTORS)},), got {theta.shape}")
    new = tuple(leaf * theta[g] for leaf, g in zip(_leaves(rotor), _GROUP))
    return eqx.tree_at(_leaves, rotor, new)


def physical_values(rotor) -> dict:
    """The physical value behind each factor: k_E, k_L [N m/rad], ζ_m, ζ_s (preset), support scale 1."""
    from hypoidjax._systems.rotor_presets import DEFAULTS

    return {
        "input_shaft_stiffness": float(_component(rotor, "input_shaft").stiffness_value),
        "output_shaft_stiffness": float(_component(rotor, "output_shaft").stiffness_value),
        "mesh_damping": float(DEFAULTS["mesh_damping_ratio"]),
        "structural_damping": float(DEFAULTS["structural_damping_ratio"]),
        "pinion_support_stiffness": 1.0,
        "gear_support_stiffness": 1.0,
    }


@eqx.filter_jit
def fixed_mesh_force(rotor, theta, omega, hb, x0):
    """``(RMS dynamic mesh force [N], converged)`` at Ω of the rotor scaled by `theta`."""
    from hypoidjax._workflows.sensitivity import response, solve_periodic

    r = scaled_rotor(rotor, theta)
    sol = solve_periodic(r, omega, hb, x0)
    return response(r, hb, sol.unknowns, sol.omega, "rms", observable="mesh_force"), sol.converged


@eqx.filter_jit
def fixed_mesh_force_grad(rotor, theta, omega, hb, x0):
    """`fixed_mesh_force` and its gradient in `theta` (reverse mode: one adjoint solve)."""
    (v, ok), g = jax.value_and_grad(lambda t: fixed_mesh_force(rotor, t, omega, hb, x0), has_aux=True)(theta)
    return v, g, ok


@eqx.filter_jit
def mesh_force_slope(rotor, theta, omega, hb, x0):
    """``(∂/∂Ω of the RMS dynamic mesh force at fixed θ, converged, unknowns)`` (implicit in Ω)."""

    def f(w):
        v, ok, x = _force_and_unknowns(rotor, theta, w, hb, x0)
        return v, (ok, x)

    g, (ok, x) = jax.grad(f, has_aux=True)(omega)
    return g, ok, x


def _force_and_unknowns(rotor, theta, omega, hb, x0):
    from hypoidjax._workflows.sensitivity import response, solve_periodic

    r = scaled_rotor(rotor, theta)
    sol = solve_periodic(r, omega, hb, x0)
    v = response(r, hb, sol.unknowns, sol.omega, "rms", observable="mesh_force")
    return v, sol.converged, jax.lax.stop_gradient(sol.unknowns)


def peak_frequency(rotor, theta, hb, x0, omega_lo, omega_hi, *, n_bisect: int = 48):
    """Ω* of the resonance peak between `omega_lo` and `omega_hi`, by bisection on the sign of ``∂A/∂Ω``.

    ``∂A/∂Ω`` is exact at each Ω (implicit derivative of the fixed-Ω solution). **Returns**
    ``(Ω*, unknowns there, slopes (left, right) of the final bracket, converged)``; not converged
    if a solve fails or the slope does not change sign over the bracket. At a smooth peak both
    slopes tend to zero; at a corner (contact loss begins at the peak) they stay finite and of
    opposite sign: see `peak_is_smooth`.
    """
    a, b = float(omega_lo), float(omega_hi)
    ga, ok_a, xa = mesh_force_slope(rotor, theta, jnp.asarray(a), hb, x0)
    gb, ok_b, xb = mesh_force_slope(rotor, theta, jnp.asarray(b), hb, xa)
    if not (bool(ok_a) and bool(ok_b)) or not (float(ga) > 0 > float(gb)):
        return 0.5 * (a + b), xa, (float(ga), float(gb)), False
    for _ in range(n_bisect):
        m = 0.5 * (a + b)
        gm, ok, xm = mesh_force_slope(rotor, theta, jnp.asarray(m), hb, xa)
        if not bool(ok):
            return m, xa, (float(ga), float(gb)), False
        if float(gm) > 0:
            a, ga, xa = m, gm, xm
        else:
            b, gb = m, gm
    return a, xa, (float(ga), float(gb)), True


def peak_is_smooth(value, omega, slopes, rtol: float = 1e-6) -> bool:
    """Whether the bracketed peak is a smooth extremum: both final slopes ≪ ``A/Ω``."""
    return max(abs(slopes[0]), abs(slopes[1])) < rtol * abs(float(value)) / abs(float(omega))


def peak_mesh_force(rotor, theta, hb, x0, omega_lo, omega_hi):
    """``(peak RMS mesh force [N], its gradient in θ, Ω*, slopes, converged)``.

    Where the peak is a smooth extremum (`peak_is_smooth`), its derivative is the fixed-Ω
    derivative at Ω* (Danskin's theorem); at a corner it is not (the fixed-Ω solution there
    is only one-sidedly differentiable) and the gradient returned must not be used.
    """
    w, x, slopes, ok = peak_frequency(rotor, theta, hb, x0, omega_lo, omega_hi)
    v, g, ok2 = fixed_mesh_force_grad(rotor, theta, jnp.asarray(w), hb, x)
    return v, g, w, slopes, ok and bool(ok2)


def central_differences(fn, theta, h: float = 1e-6):
    """``(fn(θ + h e_k) - fn(θ - h e_k)) / 2h`` for every factor k (each a full re-solve)."""
    theta = np.asarray(theta, float)
    cols = []
    for k in range(theta.size):
        e = np.zeros_like(theta)
        e[k] = h
        cols.append((np.asarray(fn(jnp.asarray(theta + e))) - np.asarray(fn(jnp.asarray(theta - e)))) / (2 * h))
    return np.stack(cols, axis=-1)


def hbm_branch(rotor, s: dict, lo_hz=20.0, hi_hz=800.0):
    """Condensed-HBM branch of `rotor` over mesh frequency; ``(branch, hz, stats)``."""
    lo, hi = float(rotor.hz_to_omega(lo_hz)), float(rotor.hz_to_omega(hi_hz))
    hb = CondensedHarmonicBalance(s["harmonics"])
    br = hj.continuation(rotor, lo, hi, hb=hb, max_step=s["max_step"], locate=False)
    stats = branch_statistics(rotor, br)
    hz = np.asarray(rotor.omega_to_hz(br.to_numpy()["omega"]))
    return br, hz, stats


def fold_frequencies(rotor, branch) -> list[float]:
    """Mesh frequencies [Hz] of the folds: sign changes of dΩ/ds, linearly interpolated."""
    d = branch.to_numpy()
    ds, w = d["domega_ds"], d["omega"]
    out = []
    for i in np.nonzero(np.sign(ds[1:]) != np.sign(ds[:-1]))[0]:
        f = ds[i] / (ds[i] - ds[i + 1])
        out.append(float(rotor.omega_to_hz(w[i] + f * (w[i + 1] - w[i]))))
    return out


def branch_state(rotor, branch, hz: float):
    """``[q, q']`` at t = 0 of the branch point nearest `hz` (use it where the branch is single-valued)."""
    d = branch.to_numpy()
    w = float(rotor.hz_to_omega(hz))
    i = int(np.argmin(np.abs(d["omega"] - w)))
    c = jnp.asarray(d["coeffs"][i])
    e = jnp.asarray(basis(np.zeros(1), branch.hb.n_harmonics)[0])
    q = e @ c
    v = branch.hb.fundamental(d["omega"][i]) * (e @ (jnp.asarray(derivative_matrix(branch.hb.n_harmonics)) @ c))
    return jnp.concatenate([q, v])
