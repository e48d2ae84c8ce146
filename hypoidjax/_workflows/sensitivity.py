"""Exact sensitivities of periodic solutions, resonance peaks and bifurcation points.

Every quantity here is the solution ``u*(p)`` of a square system ``G(u, p) = 0`` in the
unknowns of a discretisation (interfaces: `residual`, `linearise`, `unknown_shape`,
`full_coeffs`, `reduce_coeffs`), with ``p`` any array leaf of the system:

- a periodic solution at fixed Ω: ``G = R(X, Ω; p)``, the harmonic-balance residual;
- a resonance peak of a response measure ``A(X, Ω)``: ``u = (X, Ω)``,
  ``G = [R(X, Ω); ∇A · τ]`` with ``τ`` the branch tangent (the null vector of
  ``[∂R/∂X, ∂R/∂Ω]``, bordered by a fixed reference direction), i.e. ``dA/ds = 0``;
- a fold, period-doubling or Neimark-Sacker point: ``G = [R(X, Ω); g(u)]`` with ``g`` the
  minimally augmented test function of a matrix that is singular there (``∂R/∂X`` or
  ``Φ - I`` at a fold, ``Φ + I`` at period doubling, the second compound ``Φ^{(2)} - I`` at
  Neimark-Sacker, ``Φ`` the monodromy matrix without the rigid-mode multipliers).

The point is found by Newton with no derivative information flowing through the iterations
(`jax.lax.stop_gradient`). The derivative is then attached by the implicit function theorem,
``du*/dp = -(∂G/∂u)⁻¹ ∂G/∂p``, in a form that is exact in forward mode (`jax.jvp`,
`jax.jacfwd`) and in reverse mode (`jax.grad`, `eqx.filter_grad`): the returned unknowns are
``u* + δ - stop_gradient(δ)`` with ``δ = -(∂G/∂u)⁻¹ G(u*, p)`` and the LU factors of
``∂G/∂u`` held constant. The value is ``u*`` unchanged. Reverse mode then costs one transposed
solve with the stored factors and one vector-Jacobian product of ``G`` with respect to all
parameters together, whatever their number.
"""

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.tree_util as jtu
import numpy as np
from jax.scipy.linalg import lu_factor, lu_solve
from jaxtyping import Array, Float, Int

from .._fourier import basis, derivative_matrix
from .._results import RESULTS
from .._solvers.continuation import BIFURCATION_LABELS, continuation
from .._solvers.floquet import default_floquet_steps, monodromy, n_switches
from .._solvers.hbm import solve_hbm
from .._system import AbstractSystem
from .._validation import check_dof


#: Scalar response measures of a periodic signal ``s(t)`` (a DOF or an observable).
MEASURES = ("mean", "rms", "max", "min", "ptp", "amplitude")

#: Kinds of located bifurcation points.
BIFURCATION_KINDS = ("fold", "period-doubling", "neimark-sacker")


def nondifferentiable(tree):
    """`tree` with `jax.lax.stop_gradient` applied to every array leaf (other leaves kept)."""
    return jtu.tree_map(lambda a: jax.lax.stop_gradient(a) if eqx.is_array(a) else a, tree)


def _fine_phases(hb, n_fine):
    n = n_fine or 4 * hb.n_samples
    return np.arange(n) * (2 * np.pi / n)


def signal_samples(
    system: AbstractSystem,
    hb,
    x,
    omega,
    *,
    dof: int = 0,
    observable: str | Callable | None = None,
    n_fine: int | None = None,
) -> Float[Array, " n"]:
    """Samples over one response period of a DOF or an observable of the solution `x`.

    **Arguments:**

    - `system`, `hb`: the system and its discretisation; `x`: the unknowns; `omega`: Ω.
    - `dof`: the DOF sampled when `observable` is ``None``.
    - `observable`: a name in ``system.observables(t, q, v, Ω)`` (a dict of scalar signals,
      e.g. the rotor's mesh force) or a callable ``(system, t, q, v, Ω) -> scalar``.
    - `n_fine`: samples per period (default 4 x the AFT samples).
    """
    if observable is None:
        check_dof("signal_samples", dof, system.ndof)
    coeffs = hb.full_coeffs(system, x, omega)
    r = hb.n_harmonics
    phase = _fine_phases(hb, n_fine)
    e = jnp.asarray(basis(phase, r))
    q = e @ coeffs
    if observable is None:
        return q[:, dof]
    w = hb.fundamental(omega)
    v = w * (e @ (jnp.asarray(derivative_matrix(r)) @ coeffs))
    t = jnp.asarray(phase) / w
    if callable(observable):
        fn = lambda t, q, v: observable(system, t, q, v, omega)
    else:
        fn = lambda t, q, v: system.observables(t, q, v, omega)[observable]
    return jax.vmap(fn)(t, q, v)


def _peak_value(s):
    """Largest sample refined by the parabola through it and its periodic neighbours."""
    k = jnp.argmax(s)
    y0, y1, y2 = s[k - 1], s[k], jnp.take(s, (k + 1) % s.shape[0])
    curv = y0 - 2 * y1 + y2
    return y1 - jnp.where(curv < 0, (y0 - y2) ** 2 / (8 * jnp.where(curv < 0, curv, -1.0)), 0.0)


def response(
    system: AbstractSystem,
    hb,
    x,
    omega,
    measure: str = "rms",
    *,
    dof: int = 0,
    observable: str | Callable | None = None,
    n_fine: int | None = None,
):
    """A scalar measure of the periodic solution `x` at Ω (differentiable in every argument).

    **Arguments:** as [`hypoidjax.signal_samples`][], plus `measure`, one of `MEASURES`:
    ``"mean"``; ``"rms"`` of the signal minus its mean (exact from the coefficients for a DOF);
    ``"max"``, ``"min"``, ``"ptp"`` (max - min) and ``"amplitude"`` (max |s - mean|), refined by
    a parabola through the largest sample and its neighbours.
    """
    if measure not in MEASURES:
        raise ValueError(f"`response(measure={measure!r})`: expected one of {MEASURES}")
    if observable is None and measure in ("mean", "rms"):
        check_dof("response", dof, system.ndof)
        c = hb.full_coeffs(system, x, omega)[:, dof]
        return c[0] if measure == "mean" else jnp.sqrt(0.5 * jnp.sum(c[1:] ** 2))
    s = signal_samples(system, hb, x, omega, dof=dof, observable=observable, n_fine=n_fine)
    mean = jnp.mean(s)
    if measure == "mean":
        return mean
    if measure == "rms":
        return jnp.sqrt(jnp.mean((s - mean) ** 2))
    hi, lo = _peak_value(s), -_peak_value(-s)
    return {"max": hi, "min": lo, "ptp": hi - lo, "amplitude": jnp.maximum(hi - mean, mean - lo)}[measure]


def _forward_jacobian_fn(fun, u, args):
    """``fun(u, args)`` whose JVP in `args` is a product with its forward-mode Jacobian.

    The product is linear in the tangent, so reverse mode transposes it: the function is then
    reverse-differentiable even if `fun` contains loops that only forward mode can
    differentiate (dynamic-length loops, as in the scaled matrix exponentials of the monodromy).
    Costs one JVP per scalar of `args` in either mode. `fun` is closure-converted, so it may
    close over traced values.
    """
    diff, static = eqx.partition(args, eqx.is_inexact_array)
    closed = eqx.filter_closure_convert(lambda d, v: fun(v, eqx.combine(d, static)).ravel(), diff, u)

    @eqx.filter_custom_jvp
    def f(d, v, cl):
        return cl(d, v)

    @f.def_jvp
    def f_jvp(primals, tangents):
        d, v, cl = primals
        td = tangents[0]
        jac = jax.jacfwd(lambda dd: cl(dd, v))(d)
        out = cl(d, v)
        td = jtu.tree_map(
            lambda t, x: None if x is None else (jnp.zeros_like(x) if t is None else t),
            td,
            d,
            is_leaf=lambda a: a is None,
        )
        terms = [jnp.tensordot(j, t, axes=t.ndim) for j, t in zip(jtu.tree_leaves(jac), jtu.tree_leaves(td))]
        return out, sum(terms, jnp.zeros_like(out))

    return f(diff, u, closed)


def implicit_unknowns(fun: Callable, u, args, jac=None, *, forward_args: bool = False):
    """Attach implicit-function-theorem derivatives to a root `u` of ``fun(u, args) = 0``.

    **Arguments:**

    - `fun`: ``(u, args) -> (N,)`` with ``u`` of size ``N``; differentiable in `args`.
    - `u`: a converged root (its own derivatives are discarded).
    - `args`: any pytree; derivatives flow to its array leaves.
    - `jac`: ``∂fun/∂u`` at the root if known (default: `jax.jacfwd`).
    - `forward_args`: form ``∂fun/∂args`` by forward mode in both modes (for `fun` that reverse
      mode cannot differentiate; see `_forward_jacobian_fn`).

    **Returns:** `u` (same value) whose derivative with respect to `args` is
    ``-(∂fun/∂u)⁻¹ ∂fun/∂args`` in forward and reverse mode.
    """
    us = jax.lax.stop_gradient(u)
    args_c = nondifferentiable(args)
    if jac is None:
        jac = jax.jacfwd(lambda v: fun(v, args_c).ravel())(us.ravel())
    factors = jax.lax.stop_gradient(lu_factor(jac))
    if forward_args:
        g = _forward_jacobian_fn(fun, us, args)
    else:
        g = fun(us, args).ravel()
    delta = -lu_solve(factors, g).reshape(us.shape)
    return us + (delta - jax.lax.stop_gradient(delta))


def _newton(fun, u0, tol, max_steps):
    """Newton with autodiff Jacobian on ``fun(u) = 0``; ``(u, converged, residual max-norm, steps)``."""

    def val_jac(u):
        jac, r = jax.jacfwd(lambda v: (fun(v), fun(v)), has_aux=True)(u)
        return r, jac

    def cond(c):
        _, k, done = c
        return (k < max_steps) & ~done

    def body(c):
        u, k, _ = c
        r, jac = val_jac(u)
        du = -jnp.linalg.solve(jac, r)
        u_new = u + du
        small = jnp.max(jnp.abs(du)) < 1e-12 * (1 + jnp.max(jnp.abs(u_new)))
        return u_new, k + 1, small | (jnp.max(jnp.abs(r)) < 1e-3 * tol)

    u, k, _ = jax.lax.while_loop(cond, body, (u0, jnp.asarray(0), jnp.asarray(False)))
    rnorm = jnp.max(jnp.abs(fun(u)))
    ok = jnp.isfinite(rnorm) & (rnorm < tol) & jnp.all(jnp.isfinite(u))
    return u, ok, rnorm, k


class PeriodicPoint(eqx.Module):
    """A located point ``u = (X, Ω)`` of a branch: a resonance peak or a bifurcation.

    - `kind`: ``"peak"``, ``"fold"``, ``"period-doubling"`` or ``"neimark-sacker"``.
    - `x`: the discretisation's unknowns; `omega`: Ω; `value`: the response measure there.
    - `residual_norm`: max-norm of the defining system at the point; `iterations`: Newton steps.
    - `result`: [`hypoidjax.RESULTS`][]; `converged` is ``result == successful``. Derivatives of
      `x`, `omega` and `value` with respect to the system's leaves are exact (implicit function
      theorem on the defining system).
    """

    kind: str = eqx.field(static=True)
    x: Array
    omega: Float[Array, ""]
    value: Float[Array, ""]
    residual_norm: Float[Array, ""]
    iterations: Int[Array, ""]
    result: RESULTS

    @property
    def converged(self):
        return self.result == RESULTS.successful


def solve_periodic(system: AbstractSystem, omega, hb, x0=None, **solve_kwargs):
    """[`hypoidjax.solve_hbm`][] whose solution carries exact derivatives (forward and reverse).

    The Newton solve sees no tangents; the coefficients returned are attached to the system's
    leaves and to Ω by the implicit function theorem on the residual, with the structured AFT
    Jacobian ``∂R/∂X`` of `hb.linearise`. **Returns** an [`hypoidjax.HBMSolution`][] whose
    `unknowns` (pass these to [`hypoidjax.response`][]) and `coeffs` (every DOF) both carry
    the derivatives; check `converged` before using them (at an unconverged point they are
    meaningless).
    """
    omega = jnp.asarray(omega, float)
    sc = nondifferentiable(system)
    x0c = None if x0 is None else jax.lax.stop_gradient(jnp.asarray(x0, float))
    sol = solve_hbm(sc, jax.lax.stop_gradient(omega), hb, x0c, **solve_kwargs)
    x = implicit_periodic(system, hb, sol.unknowns, omega)
    coeffs = hb.full_coeffs(system, x, omega)
    return eqx.tree_at(lambda s: (s.coeffs, s.unknowns, s.omega), sol, (coeffs, x, omega))


def implicit_periodic(system: AbstractSystem, hb, x, omega):
    """The converged unknowns `x` at Ω with implicit derivatives w.r.t. `system` and Ω attached."""
    _, jx, _ = hb.linearise(nondifferentiable(system), jax.lax.stop_gradient(x), jax.lax.stop_gradient(omega))
    shape = x.shape

    def fun(v, args):
        s, w = args
        return hb.residual(s, v.reshape(shape), w).ravel()

    return implicit_unknowns(fun, x, (system, omega), jac=jx)


def _split(hb, system, u):
    shape = hb.unknown_shape(system)
    return u[:-1].reshape(shape), u[-1]


def _join(x, omega):
    return jnp.concatenate([jnp.ravel(x), jnp.atleast_1d(omega)])


def peak_system(system: AbstractSystem, hb, u, tau_ref, measure: str = "rms", *, dof=0, observable=None):
    """Defining system of an extremum of `measure` along the branch: ``[R(X, Ω); ∇A · τ]``.

    ``τ`` is the tangent ``[∂R/∂X, ∂R/∂Ω] τ = 0`` normalised by ``τ_ref · τ = 1`` (`tau_ref` a
    fixed direction near the tangent, e.g. the secant of the branch there), so the last
    equation is ``dA/ds = 0`` up to a positive factor, valid at regular points and folds alike.
    """
    x, w = _split(hb, system, u)
    r, jx, jw = hb.linearise(system, x, w)
    a = jnp.concatenate([jnp.concatenate([jx, jw[:, None]], axis=1), tau_ref[None, :]], axis=0)
    tau = jnp.linalg.solve(a, jnp.zeros(a.shape[0]).at[-1].set(1.0))
    amp = lambda v: response(system, hb, *_split(hb, system, v), measure, dof=dof, observable=observable)
    return jnp.concatenate([r, (jax.grad(amp)(u) @ tau)[None]])


def bordered_test(a, b, c):
    """Minimally augmented test function: ``g`` of ``[[A, b], [cᵀ, 0]] [v; g] = [0; 1]``.

    ``g = 0`` exactly where ``A`` is singular (for `b` not in the range of ``A`` and `c` not
    orthogonal to its null space); smooth in ``A`` near a simple singularity.
    """
    n = a.shape[0]
    m = jnp.concatenate([jnp.concatenate([a, b[:, None]], axis=1), jnp.concatenate([c, jnp.zeros(1)])[None, :]], axis=0)
    return jnp.linalg.solve(m, jnp.zeros(n + 1).at[-1].set(1.0))[-1]


def second_compound(a):
    """Second compound matrix ``a^{(2)}`` (2x2 minors, pairs ``i < j``): eigenvalues ``μ_i μ_j``."""
    n = a.shape[0]
    i, j = np.triu_indices(n, 1)
    return a[i[:, None], i[None, :]] * a[j[:, None], j[None, :]] - a[i[:, None], j[None, :]] * a[j[:, None], i[None, :]]


def reduced_monodromy(system: AbstractSystem, mono):
    """Monodromy on the quotient by the rigid-mode subspace ``span{[r, 0], [0, r]}``.

    The subspace is invariant (a free rotation stays free), so ``Qᵀ Φ Q`` with ``Q`` an
    orthonormal basis of its complement has the multipliers of ``Φ`` without the 2k neutral
    ones. Systems without rigid modes get ``Φ`` unchanged.
    """
    modes = system.rigid_modes()
    k = modes.shape[1]
    if k == 0:
        return mono
    n = system.ndof
    z = jnp.zeros_like(modes)
    v = jnp.concatenate([jnp.concatenate([modes, z], axis=0), jnp.concatenate([z, modes], axis=0)], axis=1)
    q_full, _ = jnp.linalg.qr(v, mode="complete")
    q = jax.lax.stop_gradient(q_full[:, 2 * k :])
    del n
    return q.T @ mono @ q


def _test_matrix(system, hb, u, kind, test, n_steps):
    x, w = _split(hb, system, u)
    if kind == "fold" and test == "jacobian":
        return hb.linearise(system, x, w)[1]
    mono = reduced_monodromy(system, monodromy(system, hb, hb.full_coeffs(system, x, w), w, n_steps))
    eye = lambda m: jnp.eye(m.shape[0])
    if kind == "fold":
        return mono - eye(mono)
    if kind == "period-doubling":
        return mono + eye(mono)
    c2 = second_compound(mono)
    return c2 - eye(c2)


def bifurcation_system(system: AbstractSystem, hb, u, b, c, kind: str, *, test: str = "jacobian", n_steps=None):
    """Defining system ``[R(X, Ω); g(u)]`` of a fold, period-doubling or Neimark-Sacker point.

    **Arguments:**

    - `u`: ``[X_flat, Ω]``; `b`, `c`: the bordering vectors of `bordered_test` (in this module)
      (near the left and right null vectors of the test matrix; held fixed).
    - `kind`: one of `BIFURCATION_KINDS`.
    - `test`: for folds, ``"jacobian"`` (``∂R/∂X`` singular: the fold of the discretised
      equations, for systems smooth in X) or ``"monodromy"`` (a multiplier at +1: the fold of the
      continuous-time orbit; use it for piecewise-linear forces such as the sharp backlash, whose
      sampled residual is piecewise affine in X so that ``∂R/∂X`` only jumps).
    - `n_steps`: Floquet propagator steps (default `default_floquet_steps(hb)`).
    """
    if kind not in BIFURCATION_KINDS:
        raise ValueError(f"`bifurcation_system(kind={kind!r})`: expected one of {BIFURCATION_KINDS}")
    if test not in ("jacobian", "monodromy"):
        raise ValueError(f"`bifurcation_system(test={test!r})`: expected 'jacobian' or 'monodromy'")
    x, w = _split(hb, system, u)
    r = hb.residual(system, x, w).ravel()
    a = _test_matrix(system, hb, u, kind, test, n_steps or default_floquet_steps(hb))
    return jnp.concatenate([r, bordered_test(a, b, c)[None]])


def _borders(a):
    """Left and right singular vectors of the smallest singular value of `a` (real)."""
    uu, _, vt = jnp.linalg.svd(a)
    return uu[:, -1], vt[-1]


def _attach_point(kind, fun, u0, args, tol, max_steps, value_fn, forward_args=False):
    u, ok, rnorm, k = _newton(lambda v: fun(v, nondifferentiable(args)), jax.lax.stop_gradient(u0), tol, max_steps)
    u = implicit_unknowns(fun, u, args, forward_args=forward_args)
    result = RESULTS.where(ok, RESULTS.successful, RESULTS.nonlinear_divergence)
    return PeriodicPoint(kind, u[:-1], u[-1], value_fn(u), rnorm, k, result)


@eqx.filter_jit
def resonance_peak(
    system: AbstractSystem,
    hb,
    x0,
    omega0,
    tau_ref,
    measure: str = "rms",
    *,
    dof: int = 0,
    observable=None,
    tol: float = 1e-9,
    max_steps: int = 30,
) -> PeriodicPoint:
    """Locate the extremum of `measure` along the branch near ``(x0, omega0)`` and differentiate it.

    **Arguments:**

    - `x0`, `omega0`: start (the branch point with the largest response); `tau_ref`: a
      direction near the branch tangent there, ``(N + 1,)`` (e.g. the secant through the
      neighbouring points).
    - `measure`, `dof`, `observable`: the response (see [`hypoidjax.response`][]).
    - `tol`: max-norm of the defining system accepted as converged; `max_steps`: Newton steps.

    **Returns:** a [`hypoidjax.PeriodicPoint`][] with ``kind="peak"``: `omega` the peak
    frequency, `value` the peak response; both differentiable w.r.t. the system's leaves.
    """
    tau_ref = jax.lax.stop_gradient(jnp.asarray(tau_ref, float))
    tau_ref = tau_ref / jnp.linalg.norm(tau_ref)
    fun = lambda v, s: peak_system(s, hb, v, tau_ref, measure, dof=dof, observable=observable)
    value = lambda v: response(system, hb, *_split(hb, system, v), measure, dof=dof, observable=observable)
    u0 = _join(x0, jnp.asarray(omega0, float))
    return _attach_point("peak", fun, u0, system, tol, max_steps, value)


@eqx.filter_jit
def bifurcation_point(
    system: AbstractSystem,
    hb,
    x0,
    omega0,
    kind: str,
    measure: str = "rms",
    *,
    dof: int = 0,
    observable=None,
    test: str = "jacobian",
    n_steps: int | None = None,
    tol: float = 1e-9,
    max_steps: int = 30,
) -> PeriodicPoint:
    """Locate a fold, period-doubling or Neimark-Sacker point near ``(x0, omega0)`` and differentiate it.

    Newton on [`hypoidjax.bifurcation_system`][] with borders from the singular vectors of the
    test matrix at the start; `value` is `measure` (see [`hypoidjax.response`][]) at the point.
    Its `omega` and `value` carry exact derivatives w.r.t. the system's leaves. Where the
    test uses the monodromy matrix, ``∂G/∂p`` is formed by forward mode in both modes (the
    monodromy's scaled exponentials loop a value-dependent number of times, which reverse
    mode cannot differentiate), so reverse mode then costs one JVP per parameter scalar.
    """
    n_steps = n_steps or default_floquet_steps(hb)
    u0 = jax.lax.stop_gradient(_join(x0, jnp.asarray(omega0, float)))
    b, c = _borders(_test_matrix(nondifferentiable(system), hb, u0, kind, test, n_steps))
    fun = lambda v, s: bifurcation_system(s, hb, v, b, c, kind, test=test, n_steps=n_steps)
    value = lambda v: response(system, hb, *_split(hb, system, v), measure, dof=dof, observable=observable)
    uses_monodromy = not (kind == "fold" and test == "jacobian")
    return _attach_point(kind, fun, u0, system, tol, max_steps, value, forward_args=uses_monodromy)


def branch_unknowns(system: AbstractSystem, branch, i: int, hb=None):
    """``(x, Ω)`` of branch point `i` in the discretisation's unknowns."""
    hb = branch.hb if hb is None else hb
    w = branch.omega[i]
    return hb.reduce_coeffs(system, branch.coeffs[i], w), w


def branch_secant(system: AbstractSystem, branch, i: int, hb=None):
    """Unit secant ``u_{i+1} - u_{i-1}`` of the branch at point `i` (one-sided at the ends)."""
    n = int(branch.n_points)
    lo, hi = max(i - 1, 0), min(i + 1, n - 1)
    ua = _join(*branch_unknowns(system, branch, lo, hb))
    ub = _join(*branch_unknowns(system, branch, hi, hb))
    d = ub - ua
    return d / jnp.linalg.norm(d)


def peak_start(system: AbstractSystem, branch, measure: str = "rms", hb=None, **response_kwargs):
    """Start data ``(x0, Ω0, τ_ref)`` for [`hypoidjax.resonance_peak`][]: the branch point of largest response."""
    hb = branch.hb if hb is None else hb
    n = int(branch.n_points)
    vals = np.array(
        [
            float(response(system, hb, *branch_unknowns(system, branch, i, hb), measure, **response_kwargs))
            for i in range(n)
        ]
    )
    i = int(np.nanargmax(vals))
    x, w = branch_unknowns(system, branch, i, hb)
    return x, w, branch_secant(system, branch, i, hb)


def bifurcation_starts(system: AbstractSystem, branch, kind: str, hb=None) -> list[tuple]:
    """Start guesses ``(x0, Ω0)`` for each labelled `kind` point of `branch`.

    One list per point: the midpoint of the two branch points around it, then the later and
    the earlier point. Folds come from the sign changes of ``dΩ/ds``, the other kinds from
    the branch labels.
    """
    hb = branch.hb if hb is None else hb
    n = int(branch.n_points)
    if kind == "fold":
        s = np.asarray(branch.domega_ds)[:n]
        idx = [int(i) + 1 for i in np.nonzero(np.sign(s[1:]) != np.sign(s[:-1]))[0]]
    else:
        labels = np.asarray(branch.label)[:n]
        idx = [int(i) for i in np.nonzero(labels == BIFURCATION_LABELS.index(kind))[0] if i > 0]
    out = []
    for i in idx:
        xa, wa = branch_unknowns(system, branch, i - 1, hb)
        xb, wb = branch_unknowns(system, branch, i, hb)
        out.append([(0.5 * (xa + xb), 0.5 * (wa + wb)), (xb, wb), (xa, wa)])
    return out


def branch_bifurcation_points(system: AbstractSystem, branch, kind: str, measure: str = "rms", hb=None, **kwargs):
    """Every `kind` point of `branch` located by [`hypoidjax.bifurcation_point`][].

    Each labelled point is tried from the midpoint of its two branch points, then from each of
    them; the first converged start wins. **Returns** a list of ``(point, (x0, Ω0))``, one per
    labelled point, with the [`hypoidjax.PeriodicPoint`][] (unconverged ones included: their
    `result` says so) and the start it was located from (differentiate the point by calling
    `bifurcation_point` again from that start).
    """
    hb = branch.hb if hb is None else hb
    points = []
    for starts in bifurcation_starts(system, branch, kind, hb):
        for x0, w0 in starts:
            pt = bifurcation_point(system, hb, x0, w0, kind, measure, **kwargs)
            if bool(pt.converged):
                break
        points.append((pt, (x0, w0)))
    return points


def float_leaves_as_arrays(system):
    """`system` with Python-float leaves (values not converted to arrays) as float64 arrays."""
    return jtu.tree_map(lambda a: jnp.asarray(a, float) if isinstance(a, float) else a, system)


def _leaf_filter(system, params):
    """Boolean filter tree selecting the differentiated leaves."""
    if params is None:
        return jtu.tree_map(eqx.is_inexact_array, system)
    if callable(params) and not isinstance(params, eqx.Module):
        false = jtu.tree_map(lambda _: False, system)
        leaves = params(false)
        n = len(leaves) if isinstance(leaves, (tuple, list)) else 1
        return eqx.tree_at(params, false, replace=(True,) * n if isinstance(leaves, (tuple, list)) else True)
    return params


def sensitivities(fn: Callable, system: AbstractSystem, params=None, *, mode: str = "reverse"):
    """Derivatives of ``fn(system)`` with respect to the selected leaves of `system`.

    **Arguments:**

    - `fn`: ``system -> scalar`` (reverse mode) or ``system -> array`` (forward mode), built
      from the differentiable solves of this module (`solve_periodic`, `resonance_peak`,
      `bifurcation_point`) and [`hypoidjax.response`][].
    - `params`: which leaves: ``None`` (every floating-point array leaf), a boolean filter
      tree like `system`, or a function ``system -> leaf or tuple of leaves`` (as for
      `eqx.tree_at`).
    - Python-float leaves are made arrays first (see `float_leaves_as_arrays`), so they are
      differentiated too.
    - `mode`: ``"reverse"`` (one adjoint solve for all leaves; scalar `fn`) or ``"forward"``
      (one tangent solve per parameter element; any output shape).

    **Returns:** ``(value, grads)`` with `grads` shaped like `system` (``None`` at leaves not
    selected; in forward mode each selected leaf holds ``d fn / d leaf`` of shape
    ``fn_shape + leaf_shape``).
    """
    if mode not in ("reverse", "forward"):
        raise ValueError(f"`sensitivities(mode={mode!r})`: expected 'reverse' or 'forward'")
    system = float_leaves_as_arrays(system)
    spec = _leaf_filter(system, params)
    diff, static = eqx.partition(system, spec)
    f = lambda d: fn(eqx.combine(d, static))
    if mode == "reverse":
        value, grads = jax.value_and_grad(f)(diff)
        return value, grads
    value = f(diff)
    return value, jax.jacfwd(f)(diff)


def _path_name(path) -> str:
    out = ""
    for p in path:
        if isinstance(p, jtu.GetAttrKey):
            out += ("." if out else "") + p.name
        elif isinstance(p, jtu.SequenceKey):
            out += f"[{p.idx}]"
        elif isinstance(p, jtu.DictKey):
            out += f"[{p.key!r}]"
        else:
            out += str(p)
    return out


def sensitivity_rows(system: AbstractSystem, grads, value, response_name: str = "y") -> list[dict]:
    """One row per selected scalar parameter: name, value, derivative, normalised ``(p/y) ∂y/∂p``.

    Array leaves give one row per element (``k_d.coeffs[1]``). Rows are in tree order; sort
    by ``abs(normalised)`` for a ranking.
    """
    y = float(value)
    rows = []
    gl = jtu.tree_flatten_with_path(grads, is_leaf=lambda a: a is None)[0]
    pl = dict((_path_name(p), leaf) for p, leaf in jtu.tree_flatten_with_path(float_leaves_as_arrays(system))[0])
    for path, g in gl:
        if g is None:
            continue
        name = _path_name(path)
        p = np.ravel(np.asarray(pl[name], float))
        d = np.ravel(np.asarray(g, float))
        for k in range(p.size):
            label = name if p.size == 1 else f"{name}[{k}]"
            norm = p[k] / y * d[k] if y != 0 else float("nan")
            rows.append(
                {"response": response_name, "parameter": label, "value": p[k], "derivative": d[k], "normalised": norm}
            )
    return rows


def _fold_test(system) -> str:
    """``"monodromy"`` for systems with switch functions (their sampled residual is piecewise
    affine near contact changes), else ``"jacobian"``."""
    return "monodromy" if n_switches(system) else "jacobian"


def sensitivity_report(
    system: AbstractSystem,
    *,
    at: tuple = (),
    omega_range: tuple[float, float] | None = None,
    harmonics: int = 12,
    measures: tuple[str, ...] = ("rms",),
    kinds: tuple[str, ...] = ("peak", "fold", "period-doubling"),
    dof: int = 0,
    observable=None,
    params=None,
    progress: Callable | None = None,
    **continuation_kwargs,
) -> tuple[list[dict], dict]:
    """Reverse-mode sensitivities of response measures to every selected leaf of `system`.

    **Arguments:**

    - `at`: frequencies Ω where each of `measures` of the periodic solution is differentiated
      (solved from the branch point nearest in Ω when `omega_range` is given, else from the
      linear start).
    - `omega_range`: ``(Ω_min, Ω_max)`` of a continued branch whose resonance peak
      (``"peak"``: the largest `measures[0]` and its frequency, through the peak's defining
      system) and located folds and period-doubling points (their Ω and `measures[0]`) are
      differentiated. A peak at a contact-loss corner of the branch (no smooth extremum: the
      defining system has no root) gets ``smooth: False`` in the summary: its frequency is not
      differentiated and its value's row holds the fixed-Ω derivative at the best branch
      point, which is not the peak's derivative.
    - `harmonics`: R of the harmonic balance; `kinds`: which branch responses.
    - `params`: leaf selection as in [`hypoidjax.sensitivities`][] (default every float leaf).

    **Returns:** ``(rows, summary)``: one row per (response, parameter) as
    [`hypoidjax.sensitivity_rows`][] (the `response` column names it, e.g. ``rms@1.5``,
    ``peak_rms``, ``fold1_omega``), and a summary of each response's value and status.
    """
    from .._solvers.hbm import HarmonicBalance

    system = float_leaves_as_arrays(system)
    hb = HarmonicBalance(harmonics)
    rows, summary = [], {"responses": {}}
    branch = None
    say = progress or (lambda msg: None)
    if omega_range is not None:
        kw = {"harmonics": harmonics, **continuation_kwargs}
        branch = continuation(nondifferentiable(system), *omega_range, **kw)
        summary["branch"] = {"points": int(branch.n_points), "result": branch.result_message()}
        hb = branch.hb

    def record(name, fn):
        say(f"differentiating {name}")
        value, grads = sensitivities(fn, system, params)
        summary["responses"][name] = {"value": float(value)}
        rows.extend(sensitivity_rows(system, grads, value, name))

    for w in at:
        if branch is not None and int(branch.n_points):
            n = int(branch.n_points)
            i = int(np.argmin(np.abs(np.asarray(branch.omega)[:n] - w)))
            x0 = hb.reduce_coeffs(system, branch.coeffs[i], branch.omega[i])
        else:
            x0 = None
        sol0 = solve_hbm(nondifferentiable(system), w, hb, x0)
        if not bool(sol0.converged):
            summary["responses"][f"@{w:g}"] = {"error": "harmonic balance did not converge"}
            continue
        for m in measures:

            def fixed(s, w=w, m=m, x=sol0.coeffs):
                sol = solve_periodic(s, w, hb, x)
                return response(s, hb, sol.unknowns, sol.omega, m, dof=dof, observable=observable)

            record(f"{m}@{w:g}", fixed)
    if branch is None or not int(branch.n_points):
        return rows, summary
    m0 = measures[0]
    rk = dict(dof=dof, observable=observable)
    if "peak" in kinds:
        x0, w0, tau = peak_start(system, branch, m0, **rk)
        sol = solve_hbm(nondifferentiable(system), w0, hb, x0)
        summary["responses"]["peak_branch_point"] = {"omega": float(w0)}
        pk = resonance_peak(system, hb, x0, w0, tau, m0, **rk)
        if bool(pk.converged):
            record(f"peak_{m0}", lambda s: resonance_peak(s, hb, x0, w0, tau, m0, **rk).value)
            record("peak_omega", lambda s: resonance_peak(s, hb, x0, w0, tau, m0, **rk).omega)
            for name in (f"peak_{m0}", "peak_omega"):
                summary["responses"][name].update(smooth=True, derivative="exact")
        else:
            # The peak sits at a corner of the branch (contact loss begins or ends there), not
            # at a smooth extremum: dA/ds jumps there instead of vanishing, so the peak's
            # defining system has no root. The peak value is then a function of the corner's
            # frequency, which moves with the parameters by the grazing condition; the solution
            # at the fixed corner frequency is itself only one-sidedly differentiable (the
            # corner passes through it), so Danskin's theorem does not apply and the fixed-Ω
            # derivative below is not the peak's derivative. It is recorded, and flagged.
            xs, ws = sol.coeffs, w0
            note = (
                "peak at a contact-loss corner of the branch, not a smooth extremum: the defining system "
                "has no root, the frequency is not differentiated and the value's derivative is the "
                "fixed-Ω derivative at the best branch point, not the derivative of the peak"
            )
            summary["responses"]["peak_omega"] = {"value": float(w0), "smooth": False, "note": note}

            def fixed_at_corner(s):
                q = solve_periodic(s, ws, hb, xs)
                return response(s, hb, q.unknowns, q.omega, m0, **rk)

            record(f"peak_{m0}", fixed_at_corner)
            summary["responses"][f"peak_{m0}"].update(smooth=False, derivative="not exact", note=note)
    for kind in kinds:
        if kind == "peak":
            continue
        test = _fold_test(system) if kind == "fold" else "jacobian"
        tag0 = {"fold": "fold", "period-doubling": "pd", "neimark-sacker": "ns"}[kind]
        for j, (pt, (x0, w0)) in enumerate(branch_bifurcation_points(system, branch, kind, m0, test=test, **rk), 1):
            tag = f"{tag0}{j}"
            if not bool(pt.converged):
                summary["responses"][tag] = {"error": "defining system did not converge", "omega_start": float(w0)}
                continue
            fn = lambda s, x0=x0, w0=w0, kind=kind, test=test: bifurcation_point(
                s, hb, x0, w0, kind, m0, test=test, **rk
            )
            record(f"{tag}_omega", lambda s, fn=fn: fn(s).omega)
            record(f"{tag}_{m0}", lambda s, fn=fn: fn(s).value)
    return rows, summary
