"""Composition layer: scatter-add assembly, scaling, the linear-structure identity, rigid modes."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import hypoidjax as hj
from hypoidjax._components.supports import condensation, exact_support_matrix
from hypoidjax._physics import backlash


class CubicSpring(hj.AbstractReducedComponent):
    """A component type defined outside the package: ``g = -γ z³`` on ``z = q_a - q_b``."""

    gamma: jax.Array = eqx.field(converter=lambda a: jnp.asarray(a, float))

    @property
    def ndof_local(self):
        return 2

    def basis(self):
        return jnp.array([[1.0], [-1.0]])

    def reduced_force(self, t, z, zdot, omega):
        return -self.gamma * z**3 * (1 + 0.1 * jnp.cos(omega * t))


class GroundSpring(hj.AbstractComponent):
    k: jax.Array = eqx.field(converter=lambda a: jnp.asarray(a, float))

    @property
    def ndof_local(self):
        return 1

    def stiffness(self):
        return self.k.reshape(1, 1)


class Unreduced(hj.AbstractNonlinearComponent):
    @property
    def ndof_local(self):
        return 1

    def force(self, t, q, v, omega):
        return -(q**3)


class DeadZoneSpring(hj.AbstractReducedComponent):
    """``k f(z; b)`` between two DOFs with the linear reference ``k z²/2`` kept in `stiffness`."""

    k: jax.Array = eqx.field(converter=lambda a: jnp.asarray(a, float))
    b: jax.Array = eqx.field(converter=lambda a: jnp.asarray(a, float))

    @property
    def ndof_local(self):
        return 2

    def stiffness(self):
        return self.k * jnp.array([[1.0, -1.0], [-1.0, 1.0]])

    def basis(self):
        return jnp.array([[1.0], [-1.0]])

    def reduced_force(self, t, z, zdot, omega):
        return -self.k * backlash(z, self.b) + self.k * z


def three_inertia_chain(scaling=None):
    comps = (
        hj.Inertia(2.0, 3.0),
        hj.TorsionalShaft(100.0, 0.5),
        hj.Inertia(1.0),
        CubicSpring(40.0),
        hj.Inertia(0.5, -3.0),
        hj.LinearElement(np.diag([0.1, 0.0]), np.array([[0.2, -0.1], [-0.1, 0.3]]), np.zeros((2, 2))),
    )
    maps = ((0,), (0, 1), (1,), (1, 2), (2,), (0, 2))
    return hj.Assembly(comps, maps, ("a", "b", "c"), ("i0", "shaft", "i1", "cubic", "i2", "lin"), scaling)


def hand_matrices():
    M = np.diag([2.1, 1.0, 0.5])
    C = np.array([[0.5 + 0.2, -0.5, -0.1], [-0.5, 0.5, 0.0], [-0.1, 0.0, 0.3]])
    K = np.array([[100.0, -100.0, 0.0], [-100.0, 100.0, 0.0], [0.0, 0.0, 0.0]])
    return M, C, K


SCALING = hj.Scaling(jnp.array([0.3, 2.0, 0.7]), length=0.5, time=0.2, mass=1.7)


@pytest.mark.parametrize("scaling", [None, SCALING])
def test_scatter_sum_against_hand_assembly(scaling):
    asm = three_inertia_chain(scaling)
    M, C, K = hand_matrices()
    np.testing.assert_allclose(asm.assembled("mass"), M, atol=1e-14)
    np.testing.assert_allclose(asm.assembled("damping"), C, atol=1e-14)
    np.testing.assert_allclose(asm.assembled("stiffness"), K, atol=1e-14)
    # internal units: q_SI = s q, t_SI = τ t, equations times τ² diag(s)/(m₀ ℓ²)
    sc = asm.scaling
    s, tau, fac = np.asarray(sc.coordinate), float(sc.time), float(sc.force_factor)
    np.testing.assert_allclose(asm.mass_matrix(), fac / tau**2 * np.outer(s, s) * M, rtol=1e-14)
    rng = np.random.default_rng(0)
    q, v, t, w = rng.normal(size=3), rng.normal(size=3), 0.37, 1.3
    qs, vs, ts, ws = s * q, s * v / tau, tau * t, w / tau
    z = qs[1] - qs[2]
    g = -40.0 * z**3 * (1 + 0.1 * np.cos(ws * ts))
    f_si = np.array([3.0, 0.0, -3.0]) - C @ vs - K @ qs + np.array([0.0, g, -g])
    np.testing.assert_allclose(asm.force(t, q, v, w), fac * s * f_si, rtol=1e-12)


@pytest.mark.parametrize("scaling", [None, SCALING])
def test_structure_identity_at_random_states(scaling):
    asm = three_inertia_chain(scaling)
    st = asm.structure()
    assert st.basis.shape == (3, 1)
    key = jax.random.PRNGKey(1)
    for k in jax.random.split(key, 5):
        q, v, tw = jax.random.normal(k, (3, 3))
        t, w = float(tw[0]), 1.0 + abs(float(tw[1]))
        lhs = asm.force(t, q, v, w)
        z, zd = st.basis.T @ q, st.basis.T @ v
        rhs = asm.external_force(t, w) - st.C @ v - st.K @ q + st.basis @ asm.reduced_force(t, z, zd, w)
        np.testing.assert_allclose(lhs, rhs, rtol=1e-12, atol=1e-12)


def test_rigid_mode_is_null_vector_and_counted():
    asm = three_inertia_chain(SCALING)
    # a, b joined by the shaft; c is connected only through the cubic spring (no linear stiffness)
    assert asm.n_rigid == 2
    r = asm.rigid_modes()
    K = asm.structure().K
    np.testing.assert_allclose(K @ r, 0.0, atol=1e-12)
    np.testing.assert_allclose(r.T @ r, np.eye(2), atol=1e-12)
    chain = hj.Assembly((hj.Inertia(1.0), hj.TorsionalShaft(5.0), hj.Inertia(2.0)), ((0,), (0, 1), (1,)), ("a", "b"))
    assert chain.n_rigid == 1
    np.testing.assert_allclose(chain.rigid_modes()[:, 0], np.ones(2) / np.sqrt(2), atol=1e-12)


def test_new_component_type_on_new_dofs_without_touching_assembly():
    asm = three_inertia_chain()
    bigger = asm.extend(
        [hj.Inertia(4.0), GroundSpring(7.0), hj.TorsionalShaft(3.0)], [(3,), (3,), (2, 3)], ["i3", "g", "s3"], ["d"]
    )
    assert bigger.ndof == 4 and bigger.n_rigid == 1  # c and d are grounded now; a-b still turns freely
    K = bigger.assembled("stiffness")
    expected = np.zeros((4, 4))
    expected[:3, :3] = hand_matrices()[2]
    expected[2:, 2:] += 3.0 * np.array([[1, -1], [-1, 1]])
    expected[3, 3] += 7.0
    np.testing.assert_allclose(K, expected, atol=1e-14)
    assert bigger.structure() is not None
    with_unreduced = asm.extend([Unreduced()], [(0,)], ["u"])
    assert with_unreduced.structure() is None
    # at q = 1: the shaft is unstretched, so DOF a carries its torque 3 and the cubic -1
    np.testing.assert_allclose(with_unreduced.force(0.0, jnp.ones(3), jnp.zeros(3), 1.0)[0], 2.0)


def test_bad_maps_and_names_are_refused():
    with pytest.raises(ValueError, match="dof_maps"):
        hj.Assembly((hj.Inertia(1.0),), ((0, 1),), ("a", "b"))
    with pytest.raises(ValueError, match="dof_maps"):
        hj.Assembly((hj.Inertia(1.0),), ((2,),), ("a", "b"))
    with pytest.raises(ValueError, match="component_names"):
        hj.Assembly((hj.Inertia(1.0), hj.Inertia(1.0)), ((0,), (1,)), ("a", "b"), ("x", "x"))
    with pytest.raises(ValueError, match="inertia"):
        hj.Inertia(-1.0)
    with pytest.raises(ValueError, match="no component"):
        three_inertia_chain().component("nope")


def test_static_equilibrium_through_a_dead_zone():
    # torque T on a, -T on b through a dead-zone spring k f(q_a - q_b; b) and a ground spring on b
    k, b, T, kg = 50.0, 0.2, 3.0, 20.0
    comps = (hj.Inertia(1.0, T), DeadZoneSpring(k, b), hj.Inertia(1.0), GroundSpring(kg))
    asm = hj.Assembly(comps, ((0,), (0, 1), (1,), (1,)), ("a", "b"))
    q = asm.static_equilibrium()
    # closed form: q_b = T/kg, q_a - q_b = b + T/k
    np.testing.assert_allclose(q, [T / kg + b + T / k, T / kg], rtol=1e-12)


def test_time_varying_support_is_exact_condensation_and_averages_to_the_time_invariant_one():
    shaft = hj.shaft_assembly_example("pinion", radial_to_axial=2.18, length_factor=0.62, elements_per_span=2)
    tv = hj.support_from_assembly(shaft, (1, 2), time_varying=True, n_teeth=14)
    ti = hj.support_from_assembly(shaft, (1, 2), n_teeth=14)
    np.testing.assert_allclose(tv.time_invariant().stiffness(), ti.stiffness(), rtol=1e-12)
    omega = 2 * np.pi * 300.0
    ts = jnp.linspace(0.0, 0.3, 7)
    exact = jax.vmap(lambda t: exact_support_matrix(tv, t, omega))(ts)
    fast = jax.vmap(lambda t: tv.matrix_at(t, omega))(ts)
    np.testing.assert_allclose(fast, exact, rtol=0, atol=1e-12 * float(jnp.max(jnp.abs(exact))))
    # the orbit makes it vary (Fig 5.6: about 1.6 % in k_xx of bearing 1 alone)
    var = float(jnp.max(exact[:, 0, 0]) - jnp.min(exact[:, 0, 0])) / float(ti.stiffness()[0, 0])
    assert 1e-3 < var < 0.1
    # reactions: shaft statics, the support's force on the body equals the sum of bearing forces
    q = jnp.array([2e-6, -1e-6, 3e-6, 1e-5, -2e-5, 0.0])
    for t in ts[:3]:
        kb = shaft.bearing_matrices(tv.cage_angles(t, omega))
        k6, rec = condensation(shaft, kb)
        dF = tv.reactions(t, q, omega) - tv.operating_loads
        np.testing.assert_allclose(jnp.sum(dF[:, :3], axis=0), (k6 @ q)[:3], rtol=1e-9, atol=1e-9)
        full = tv.operating_loads + jnp.einsum("jab,jb->ja", kb[:, :5, :5], jnp.einsum("jab,b->ja", rec, q[:5]))
        np.testing.assert_allclose(tv.reactions(t, q, omega), full, rtol=1e-10, atol=1e-9)
