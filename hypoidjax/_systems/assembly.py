"""Composition layer: components on local coordinates, scattered onto global DOFs.

A **component** ([`hypoidjax.AbstractComponent`][]) owns `ndof_local` coordinates and reports,
in SI units on those coordinates,

- constant matrices `mass()`, `damping()`, `stiffness()` (default zero);
- `external_force(t, omega)`: state-independent excitation (default zero);
- if it is an [`hypoidjax.AbstractNonlinearComponent`][]: `force(t, q, v, omega)`, the
  nonlinear or time-varying rest of its generalised force, so that its total force is
  ``external_force - C v - K q + force``;
- if it is an [`hypoidjax.AbstractReducedComponent`][]: that rest acts through a few local
  coordinates, ``force = B g(t, Bᵀq, Bᵀv)`` with `basis()` ``B`` and `reduced_force` ``g``.

``t`` is time [s] and ``omega`` the excitation (mesh) frequency [rad/s] at the component level.

An [`hypoidjax.Assembly`][] holds a tuple of components and, per component, the static
tuple of global DOF indices its local coordinates map to. It *is* an
[`hypoidjax.AbstractSystem`][]: `mass_matrix` and `force` are scatter-add sums. A new
component type is a new subclass; nothing here changes.

**Scaling.** Solvers see the assembly in internal units ([`hypoidjax.Scaling`][]): time
``t = t_SI/τ``, coordinates ``q = q_SI/s`` (per DOF: a length ``ℓ`` for translations, ``ℓ/r``
for rotations), Ω ``= ω τ``, and the equations multiplied by ``τ² diag(s)/(m₀ ℓ²)`` so that
``M = diag(s) M_SI diag(s)/(m₀ ℓ²)`` stays symmetric. The reduced coordinates are
``z = z_SI/ℓ``. With ``ℓ`` = half backlash, ``τ`` = 1/(mesh natural frequency) and ``m₀`` the
mesh's effective mass, the mesh's dead zone is ``±1`` and its stiffness 1, as in chapter 3.
The default scaling is the identity (SI).
"""

import abc

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .. import _linalg
from .._host import array_module, float_array
from .._system import AbstractSystem, LinearStructure


_arr = float_array


class AbstractComponent(eqx.Module):
    """A physical component on its own `ndof_local` coordinates (linear part, SI units).

    Subclasses implement `ndof_local` and override the matrices they have; every default is
    zero. Components may also provide `observables` (physical outputs, SI) and
    `switch_functions` (zeros where their force kinks or jumps).
    """

    @property
    @abc.abstractmethod
    def ndof_local(self) -> int:
        """Number of local coordinates (static)."""

    def mass(self) -> Float[Array, "n n"]:
        """Constant local mass matrix [kg, kg m²] (default zero)."""
        return jnp.zeros((self.ndof_local, self.ndof_local))

    def damping(self) -> Float[Array, "n n"]:
        """Constant local viscous damping matrix (default zero)."""
        return jnp.zeros((self.ndof_local, self.ndof_local))

    def stiffness(self) -> Float[Array, "n n"]:
        """Constant local stiffness matrix (default zero)."""
        return jnp.zeros((self.ndof_local, self.ndof_local))

    def external_force(self, t, omega) -> Float[Array, " n"]:
        """State-independent generalised force [N, N m] at time `t` [s] (default zero)."""
        del t, omega
        return jnp.zeros(self.ndof_local)

    def switch_functions(self, t, q, omega) -> Float[Array, " s"]:
        """Functions of time [s], local state [m] and Ω [rad/s] that vanish where the force kinks or jumps.

        Default none. They must use the same expressions as `force` (a transmission error
        moves a contact with the mesh phase).
        """
        del t, q, omega
        return jnp.zeros((0,))

    def observables(self, t, q, v, omega) -> dict:
        """Physical outputs (SI) at one instant from the local state (default none)."""
        del t, q, v, omega
        return {}

    def jacobian_piecewise_constant(self) -> bool:
        """Whether the local force's Jacobians in ``(q, v)`` are constant between the zeros of
        `switch_functions` (static). True here: constant matrices and a state-independent
        `external_force`."""
        return True


class AbstractNonlinearComponent(AbstractComponent):
    """A component with a nonlinear or time-varying force besides its constant matrices."""

    def jacobian_piecewise_constant(self) -> bool:
        """False unless a subclass knows better (see `AbstractComponent`)."""
        return False

    @abc.abstractmethod
    def force(self, t, q, v, omega) -> Float[Array, " n"]:
        """The nonlinear/time-varying part of the local generalised force (SI)."""


class AbstractReducedComponent(AbstractNonlinearComponent):
    """A nonlinear component whose force acts through a few coordinates ``z = Bᵀ q``.

    Implements ``force = B g(t, Bᵀq, Bᵀv; ω)``; subclasses give `basis` and `reduced_force`.
    """

    @abc.abstractmethod
    def basis(self) -> Float[Array, "n m"]:
        """Local basis ``B`` ``(ndof_local, m)`` of the coordinates the force acts through."""

    @abc.abstractmethod
    def reduced_force(self, t, z, zdot, omega) -> Float[Array, " m"]:
        """``g(t, z, ż; ω)`` [N] on the coordinates ``z = Bᵀq`` [m]."""

    def force(self, t, q, v, omega):
        b = self.basis()
        return b @ self.reduced_force(t, b.T @ q, b.T @ v, omega)


class AbstractTimeVaryingComponent(AbstractComponent):
    """A component with a time-varying linear part that has an orbit-averaged counterpart."""

    @abc.abstractmethod
    def time_invariant(self) -> AbstractComponent:
        """The component with its time variation averaged out."""


class Scaling(eqx.Module):
    """Internal units of an [`hypoidjax.Assembly`][] (see the module docstring).

    - `coordinate`: ``s`` ``(ndof,)``, SI value of one internal unit of each DOF [m or rad].
    - `length`: ``ℓ`` [m], unit of the reduced coordinates and switch functions.
    - `time`: ``τ`` [s]; Ω ``= ω τ``.
    - `mass`: ``m₀`` [kg].
    """

    coordinate: Float[Array, " ndof"] = eqx.field(converter=_arr)
    length: Float[Array, ""] = eqx.field(converter=_arr, default=1.0)
    time: Float[Array, ""] = eqx.field(converter=_arr, default=1.0)
    mass: Float[Array, ""] = eqx.field(converter=_arr, default=1.0)

    @property
    def force_factor(self):
        """``τ²/(m₀ ℓ²)``: internal generalised force per ``s ⊙`` SI force."""
        return self.time**2 / (self.mass * self.length**2)

    def hz_to_omega(self, hz):
        """Excitation frequency [Hz] → internal Ω (NumPy for concrete values, else traced)."""
        xp = array_module(hz, self.time)
        return 2 * np.pi * xp.asarray(hz, float) * xp.asarray(self.time)

    def omega_to_hz(self, omega):
        """Internal Ω → excitation frequency [Hz] (NumPy for concrete values, else traced)."""
        xp = array_module(omega, self.time)
        return xp.asarray(omega, float) / (2 * np.pi * xp.asarray(self.time))


def _check_maps(components, dof_maps, ndof):
    if len(components) != len(dof_maps):
        raise ValueError(
            f"`Assembly(dof_maps=...)` got {len(dof_maps)} index tuples for {len(components)} components; "
            "expected one per component."
        )
    for i, (c, m) in enumerate(zip(components, dof_maps)):
        if not isinstance(c, AbstractComponent):
            raise ValueError(
                f"`Assembly(components=...)` entry {i} is {type(c).__name__}; expected an AbstractComponent."
            )
        if len(m) != c.ndof_local or len(set(m)) != len(m) or any(not (0 <= j < ndof) for j in m):
            raise ValueError(
                f"`Assembly(dof_maps=...)` entry {i} ({type(c).__name__}) is {m!r}; expected "
                f"{c.ndof_local} distinct global indices in [0, {ndof})."
            )


class Assembly(AbstractSystem):
    """Components on global DOFs: an [`hypoidjax.AbstractSystem`][] in internal units.

    **Arguments:**

    - `components`: tuple of [`hypoidjax.AbstractComponent`][]s.
    - `dof_maps`: per component, the global DOF index of each local coordinate (static).
    - `dof_names`: one name per global DOF (static); their count is `ndof`.
    - `component_names`: one name per component (static; default ``c0, c1, ...``).
    - `scaling`: [`hypoidjax.Scaling`][] (default: SI).
    - `n_rigid`: number of free rigid-body motions (null space of the assembled stiffness);
      computed from the matrices when not given (static).
    - `frozen_structure`: leave it ``None``; `frozen()` sets it inside the solvers.

    Every matrix and force is evaluated in SI by the components and scaled here.
    """

    components: tuple[AbstractComponent, ...]
    dof_maps: tuple[tuple[int, ...], ...] = eqx.field(static=True)
    dof_names: tuple[str, ...] = eqx.field(static=True)
    component_names: tuple[str, ...] = eqx.field(static=True, default=None)
    scaling: Scaling = None
    n_rigid: int = eqx.field(static=True, default=None)
    frozen_structure: LinearStructure | None = None

    def __post_init__(self):
        self.components = tuple(self.components)
        self.dof_maps = tuple(tuple(int(j) for j in m) for m in self.dof_maps)
        self.dof_names = tuple(self.dof_names)
        if self.component_names is None:
            self.component_names = tuple(f"c{i}" for i in range(len(self.components)))
        self.component_names = tuple(self.component_names)
        if self.scaling is None:
            self.scaling = Scaling(jnp.ones(len(self.dof_names)))
        _check_maps(self.components, self.dof_maps, len(self.dof_names))
        if len(self.component_names) != len(self.components) or len(set(self.component_names)) != len(self.components):
            raise ValueError(
                f"`Assembly(component_names=...)` got {self.component_names!r}; expected "
                f"{len(self.components)} distinct names."
            )
        if self.n_rigid is None:
            sc = np.asarray(self.scaling.coordinate)
            self.n_rigid = count_rigid_modes(
                self._assembled_numpy("mass") * np.outer(sc, sc), self._assembled_numpy("stiffness") * np.outer(sc, sc)
            )

    def __check_init__(self):
        if self.scaling.coordinate.shape != (len(self.dof_names),):
            raise ValueError(
                f"`Assembly(scaling=...)` has coordinate scales of shape {self.scaling.coordinate.shape}; "
                f"expected ({len(self.dof_names)},)."
            )

    @property
    def ndof(self) -> int:
        return len(self.dof_names)

    def component(self, name: str) -> AbstractComponent:
        """The component called `name`."""
        try:
            return self.components[self.component_names.index(name)]
        except ValueError:
            raise ValueError(f"no component {name!r}; expected one of {self.component_names}") from None

    def dof(self, name: str) -> int:
        """Global index of the DOF called `name`."""
        try:
            return self.dof_names.index(name)
        except ValueError:
            raise ValueError(f"no DOF {name!r}; expected one of {self.dof_names}") from None

    def replace(self, name: str, component: AbstractComponent) -> "Assembly":
        """The assembly with component `name` replaced (same DOF map, same number of local DOFs)."""
        i = self.component_names.index(name)
        if component.ndof_local != self.components[i].ndof_local:
            raise ValueError(
                f"`Assembly.replace({name!r}, ...)` got a component with {component.ndof_local} local DOFs; "
                f"expected {self.components[i].ndof_local}."
            )
        comps = self.components[:i] + (component,) + self.components[i + 1 :]
        return type(self)(comps, self.dof_maps, self.dof_names, self.component_names, self.scaling)

    def extend(self, components, dof_maps, names, new_dof_names=(), new_coordinate_scales=None) -> "Assembly":
        """A larger assembly: extra components, optionally on new DOFs appended at the end.

        `dof_maps` index the extended DOF list (old DOFs first, then `new_dof_names`);
        `new_coordinate_scales` are the internal units of the new DOFs (default ``ℓ``).
        """
        new_dof_names = tuple(new_dof_names)
        sc = self.scaling
        extra = (
            jnp.full(len(new_dof_names), sc.length) if new_coordinate_scales is None else _arr(new_coordinate_scales)
        )
        scaling = Scaling(jnp.concatenate([sc.coordinate, extra]), sc.length, sc.time, sc.mass)
        return type(self)(
            self.components + tuple(components),
            self.dof_maps + tuple(tuple(m) for m in dof_maps),
            self.dof_names + new_dof_names,
            self.component_names + tuple(names),
            scaling,
        )

    def excitation_periodic(self) -> bool:
        """False while a time-varying component (roller orbit) is left: use `time_invariant()` for HBM."""
        return not any(isinstance(c, AbstractTimeVaryingComponent) for c in self.components)

    def time_invariant(self) -> "Assembly":
        """Every [`hypoidjax.AbstractTimeVaryingComponent`][] replaced by its average."""
        comps = tuple(c.time_invariant() if isinstance(c, AbstractTimeVaryingComponent) else c for c in self.components)
        return type(self)(comps, self.dof_maps, self.dof_names, self.component_names, self.scaling, self.n_rigid)

    def assembled(self, which: str) -> Float[Array, "ndof ndof"]:
        """Global SI matrix ``"mass"``, ``"damping"`` or ``"stiffness"`` (scatter-add of the components')."""
        out = jnp.zeros((self.ndof, self.ndof))
        for c, m in zip(self.components, self.dof_maps):
            p = np.zeros((self.ndof, len(m)))
            p[np.asarray(m), np.arange(len(m))] = 1.0
            out = out + p @ getattr(c, which)() @ p.T
        return out

    def _assembled_numpy(self, which: str) -> np.ndarray:
        out = np.zeros((self.ndof, self.ndof))
        for c, m in zip(self.components, self.dof_maps):
            out[np.ix_(np.asarray(m), np.asarray(m))] += np.asarray(getattr(c, which)())
        return out

    def _scatter(self, parts):
        out = jnp.zeros(self.ndof)
        for p, m in zip(parts, self.dof_maps):
            out = out.at[np.asarray(m)].add(p)
        return out

    def _scaled(self, mat, order: int):
        """Internal matrix from an SI one; `order` 0 (mass), 1 (damping), 2 (stiffness)."""
        sc = self.scaling
        s = sc.coordinate
        return mat * s[:, None] * s[None, :] * sc.time**order / (sc.mass * sc.length**2)

    def to_si(self, t, q, v, omega):
        """SI time [s], coordinates, velocities and excitation frequency [rad/s] from internal ones."""
        sc = self.scaling
        return t * sc.time, q * sc.coordinate, v * sc.coordinate / sc.time, omega / sc.time

    def physical_coordinates(self, q):
        """SI coordinates [m, rad] of internal ones (any leading axes)."""
        return q * self.scaling.coordinate

    def hz_to_omega(self, hz):
        """Excitation (mesh) frequency [Hz] → the solvers' Ω."""
        return self.scaling.hz_to_omega(hz)

    def omega_to_hz(self, omega):
        """The solvers' Ω → excitation (mesh) frequency [Hz]."""
        return self.scaling.omega_to_hz(omega)

    def seconds(self, t):
        """Internal time → seconds."""
        return t * self.scaling.time

    def frozen(self) -> "Assembly":
        """This assembly with its linear structure evaluated once (see `AbstractSystem.frozen`).

        `structure`, `mass_matrix`, `basis` and `rigid_modes` then return the stored arrays, and
        `force` is the structure's identity ``f_e - C q' - K q + B g(Bᵀq, Bᵀq')`` (equal to the
        components' sum, tested) instead of every component's matrices again. An assembly
        without a structure (a nonlinear component that is not reduced) is returned unchanged.
        """
        if self.frozen_structure is not None:
            return self
        s = self.structure()
        if s is None:
            return self
        return eqx.tree_at(lambda a: a.frozen_structure, self, s.with_spectrum(), is_leaf=lambda x: x is None)

    def mass_matrix(self):
        if self.frozen_structure is not None:
            return self.frozen_structure.M
        return self._scaled(self.assembled("mass"), 0)

    def _local_force(self, c, m, t, q, v, omega, linear: bool = True, nonlinear: bool = True):
        idx = np.asarray(m)
        ql, vl = q[idx], v[idx]
        f = c.external_force(t, omega)
        if linear:
            f = f - c.damping() @ vl - c.stiffness() @ ql
        if nonlinear and isinstance(c, AbstractNonlinearComponent):
            f = f + c.force(t, ql, vl, omega)
        return f

    def force(self, t, q, v, omega):
        s = self.frozen_structure
        if s is not None:
            b = s.basis
            g = self.reduced_force(t, b.T @ q, b.T @ v, omega)
            return self.external_force(t, omega) - s.C @ v - s.K @ q + b @ g
        ts, qs, vs, ws = self.to_si(t, q, v, omega)
        parts = [self._local_force(c, m, ts, qs, vs, ws) for c, m in zip(self.components, self.dof_maps)]
        return self.scaling.force_factor * self.scaling.coordinate * self._scatter(parts)

    def has_structure(self) -> bool:
        """Whether every nonlinear component is reduced (then `structure` is not ``None``)."""
        return self.frozen_structure is not None or not any(
            isinstance(c, AbstractNonlinearComponent) and not isinstance(c, AbstractReducedComponent)
            for c in self.components
        )

    def structure(self) -> LinearStructure | None:
        """``(M, C, K, B, rigid modes)`` in internal units, or ``None`` if a nonlinear component is not reduced."""
        if self.frozen_structure is not None:
            return self.frozen_structure
        if not self.has_structure():
            return None
        return LinearStructure(
            self.mass_matrix(),
            self._scaled(self.assembled("damping"), 1),
            self._scaled(self.assembled("stiffness"), 2),
            self.basis(),
            self.rigid_modes(),
        )

    def basis(self) -> Float[Array, "ndof m"]:
        """Block basis of the reduced components, internal units ``diag(s) B_SI / ℓ``."""
        if self.frozen_structure is not None:
            return self.frozen_structure.basis
        cols = []
        for c, m in zip(self.components, self.dof_maps):
            if isinstance(c, AbstractReducedComponent):
                b = c.basis()
                cols.append(jnp.zeros((self.ndof, b.shape[1])).at[np.asarray(m)].set(b))
        if not cols:
            return jnp.zeros((self.ndof, 0))
        return jnp.concatenate(cols, axis=1) * self.scaling.coordinate[:, None] / self.scaling.length

    def external_force(self, t, omega):
        sc = self.scaling
        ts, ws = t * sc.time, omega / sc.time
        parts = [c.external_force(ts, ws) for c in self.components]
        return sc.force_factor * sc.coordinate * self._scatter(parts)

    def reduced_force(self, t, z, zdot, omega):
        sc = self.scaling
        ts, ws = t * sc.time, omega / sc.time
        out, k = [], 0
        for c in self.components:
            if isinstance(c, AbstractReducedComponent):
                mloc = c.basis().shape[1]
                zi, zdi = z[k : k + mloc] * sc.length, zdot[k : k + mloc] * sc.length / sc.time
                out.append(c.reduced_force(ts, zi, zdi, ws))
                k += mloc
        if not out:
            return jnp.zeros((0,))
        return jnp.concatenate(out) * sc.time**2 / (sc.mass * sc.length)

    def rigid_modes(self):
        """The `n_rigid` null vectors of the internal stiffness, orthonormal, largest entry positive."""
        if self.n_rigid == 0:
            return jnp.zeros((self.ndof, 0))
        if self.frozen_structure is not None:
            return self.frozen_structure.rigid_modes
        k = self._scaled(self.assembled("stiffness"), 2)
        _, vecs = jnp.linalg.eigh(0.5 * (k + k.T))
        r = vecs[:, : self.n_rigid]
        sign = jnp.sign(jnp.take_along_axis(r, jnp.argmax(jnp.abs(r), axis=0)[None], axis=0))
        return r * sign

    def jacobian_piecewise_constant(self) -> bool:
        """True when every component's is (static; see `AbstractSystem`)."""
        return all(c.jacobian_piecewise_constant() for c in self.components)

    def switch_functions(self, t, q, omega):
        ts, qs, _, ws = self.to_si(t, q, q, omega)
        parts = [c.switch_functions(ts, qs[np.asarray(m)], ws) for c, m in zip(self.components, self.dof_maps)]
        return jnp.concatenate(parts) / self.scaling.length

    def observables(self, t, q, v, omega) -> dict:
        """Every component's observables (SI) at one instant of the internal state."""
        ts, qs, vs, ws = self.to_si(t, q, v, omega)
        out = {}
        for c, m in zip(self.components, self.dof_maps):
            idx = np.asarray(m)
            for key, val in c.observables(ts, qs[idx], vs[idx], ws).items():
                if key in out:
                    raise ValueError(f"two components report the observable {key!r}")
                out[key] = val
        return out

    def mean_force(self, q, n_samples: int = 16, omega=1.0):
        """Force averaged over one excitation period at the constant state `q` (zero velocity)."""
        t = self.period(_arr(omega)) * jnp.arange(n_samples) / n_samples
        f = jax.vmap(self.force, in_axes=(0, None, None, None))(t, q, jnp.zeros_like(q), _arr(omega))
        return jnp.mean(f, axis=0)

    def static_equilibrium(self, q0=None, n_chord: int = 60, n_newton: int = 4, omega=1.0):
        """Constant state where the period-averaged force vanishes, zero along the rigid modes.

        Chord iterations with the assembled stiffness ``K`` (which holds the mesh's reference
        spring), ``q ← q + [K R; Rᵀ 0]⁻¹ [F̄(q); -Rᵀq]``, walk through a dead zone at a rate
        set by the load and converge geometrically once in contact; a few Newton steps
        (autodiff Jacobian) then polish. ``R`` = `rigid_modes`; `q0` defaults to zero.
        """
        r = self.rigid_modes()
        k = r.shape[1]
        n = self.ndof
        q0 = jnp.zeros(n) if q0 is None else jnp.asarray(q0, float)
        kmat = self._scaled(self.time_invariant().assembled("stiffness"), 2)
        lu = jax.scipy.linalg.lu_factor(jnp.block([[kmat, r], [r.T, jnp.zeros((k, k))]]))

        def chord(_, q):
            f = self.mean_force(q, omega=omega)
            return q + jax.scipy.linalg.lu_solve(lu, jnp.concatenate([f, -r.T @ q]))[:n]

        def newton(_, q):
            f = self.mean_force(q, omega=omega)
            j = jax.jacfwd(self.mean_force)(q, omega=omega)
            a = jnp.block([[-j, r], [r.T, jnp.zeros((k, k))]])
            return q + _linalg.solve(a, jnp.concatenate([f, -r.T @ q]))[:n]

        q = jax.lax.fori_loop(0, n_chord, chord, q0)
        return jax.lax.fori_loop(0, n_newton, newton, q)

    def reference_state(self):
        """Static equilibrium (period-averaged force zero, zero mean along the rigid modes)."""
        return _static_equilibrium(self)


@eqx.filter_jit
def _static_equilibrium(system: Assembly):
    return system.static_equilibrium()


def count_rigid_modes(mass, stiffness, rtol: float = 1e-12) -> int:
    """Number of zero eigenvalues of ``K φ = λ M φ`` (relative to the largest), from concrete matrices."""
    import scipy.linalg

    m = np.asarray(mass)
    k = np.asarray(stiffness)
    lam = scipy.linalg.eigh(0.5 * (k + k.T), 0.5 * (m + m.T), eigvals_only=True)
    return int(np.sum(np.abs(lam) <= rtol * max(np.max(np.abs(lam)), 1e-300)))
