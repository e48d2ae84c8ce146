"""Batched parametric sweeps: one compiled call over a stack of parameter sets.

A batch of systems is one system whose array leaves carry a leading batch axis
(`stack_systems`, or [`hypoidjax.parameter_grid`][] for a grid over chosen leaves); static
metadata must agree. `jax.vmap` then runs the solvers over the batch in one compiled call:
the harmonic-balance Newton, the continuation loop (a `lax.while_loop` over fixed buffers,
so a batch runs until its last member finishes) and the time-integrated steady state. Every
member keeps its own result code.
"""

from collections.abc import Callable, Sequence

import equinox as eqx
import jax.numpy as jnp
import jax.tree_util as jtu
import numpy as np

from .._solvers.continuation import continuation
from .._solvers.hbm import solve_hbm
from .._solvers.integrate import steady_state
from .._system import AbstractSystem


def stack_systems(systems: Sequence[AbstractSystem]) -> AbstractSystem:
    """One system whose array leaves stack those of `systems` along a new leading axis.

    Raises ``ValueError`` if the systems differ in structure or static metadata.
    """
    systems = list(systems)
    if not systems:
        raise ValueError("`stack_systems(systems=[])`: expected at least one system")
    first = jtu.tree_structure(systems[0])
    for i, s in enumerate(systems[1:], 1):
        if jtu.tree_structure(s) != first:
            raise ValueError(
                f"`stack_systems(systems=...)`: system {i} differs from system 0 in structure or static fields"
            )
    return jtu.tree_map(lambda *a: jnp.stack([jnp.asarray(x) for x in a]), *systems)


def batch_size(stacked: AbstractSystem) -> int:
    """Leading-axis size shared by the array leaves of a stacked system."""
    sizes = {a.shape[0] for a in jtu.tree_leaves(stacked) if eqx.is_array(a)}
    if len(sizes) != 1:
        raise ValueError(f"`batch_size`: the array leaves have different leading sizes {sorted(sizes)}")
    return sizes.pop()


def unstack(stacked, i: int):
    """Member `i` of a stacked pytree (system, solution or branch)."""
    return jtu.tree_map(lambda a: a[i] if eqx.is_array(a) else a, stacked)


def parameter_grid(system: AbstractSystem, where: Callable, values: Sequence) -> AbstractSystem:
    """`system` stacked over the rows of `values`, with the leaves `where(system)` set per row.

    **Arguments:**

    - `where`: ``system -> tuple of leaves`` (as for `eqx.tree_at`).
    - `values`: ``(B, n_leaves)`` (one column per selected leaf, broadcast to its shape).

    Every other leaf is broadcast to the batch, so the result vmaps over axis 0.
    """
    values = np.atleast_2d(np.asarray(values, float))
    b = values.shape[0]
    leaves = where(system)
    single = not isinstance(leaves, (tuple, list))
    leaves = (leaves,) if single else tuple(leaves)
    if values.shape[1] != len(leaves):
        raise ValueError(
            f"`parameter_grid(values=...)` has {values.shape[1]} columns; expected {len(leaves)} (one per leaf)"
        )
    batched = jtu.tree_map(lambda a: jnp.broadcast_to(a, (b, *jnp.shape(a))) if eqx.is_array(a) else a, system)
    new = tuple(
        jnp.broadcast_to(jnp.asarray(values[:, k]).reshape(b, *([1] * jnp.ndim(leaf))), (b, *jnp.shape(leaf)))
        for k, leaf in enumerate(leaves)
    )
    return eqx.tree_at(lambda s: tuple(where(s)) if not single else where(s), batched, new if not single else new[0])


def batched_solve_hbm(stacked: AbstractSystem, omega, hb, coeffs0=None, **kwargs):
    """[`hypoidjax.solve_hbm`][] for every member of `stacked` at the same Ω, in one call.

    `coeffs0` is ``None``, one start shared by all, or one per member (leading batch axis).
    The Levenberg-Marquardt fallback is off unless ``damped_fallback=True`` is passed: under
    `vmap` its `lax.cond` becomes a select, so every member would pay for the fallback solve.
    Unconverged members say so in their `result`. **Returns** a batched
    [`hypoidjax.HBMSolution`][].
    """
    kwargs = {"damped_fallback": False, **kwargs}
    b = batch_size(stacked)
    if coeffs0 is None:
        return eqx.filter_vmap(lambda s: solve_hbm(s, omega, hb, **kwargs))(stacked)
    c = jnp.asarray(coeffs0, float)
    if c.ndim == len(hb.unknown_shape(unstack(stacked, 0))):
        c = jnp.broadcast_to(c, (b, *c.shape))
    return eqx.filter_vmap(lambda s, x: solve_hbm(s, omega, hb, x, **kwargs))(stacked, c)


def batched_continuation(stacked: AbstractSystem, omega_min: float, omega_max: float, **kwargs):
    """[`hypoidjax.continuation`][] of every member of `stacked`, as one compiled loop.

    Keyword arguments are those of `continuation` (shared by all members; `throw` must stay
    off). The bifurcations are not located (``locate=False``: locating is a per-branch
    refinement after the loop); locate them per member if needed. **Returns** a batched
    [`hypoidjax.Branch`][]: `unstack(branches, i)` is member i.
    """
    if kwargs.get("throw"):
        raise ValueError("`batched_continuation(throw=True)`: read each member's `result` instead")
    if kwargs.get("locate"):
        raise ValueError("`batched_continuation(locate=True)`: locate the points of each member separately")
    kwargs = {**kwargs, "locate": False}
    return eqx.filter_vmap(lambda s: continuation(s, omega_min, omega_max, **kwargs))(stacked)


def batched_steady_state(stacked: AbstractSystem, omega, y0=None, options=None, **overrides):
    """Time-integrated steady state ([`hypoidjax.steady_state`][]) of every member at Ω."""
    if y0 is None:
        return eqx.filter_vmap(lambda s: steady_state(s, omega, None, options, **overrides))(stacked)
    y0 = jnp.asarray(y0, float)
    if y0.ndim == 1:
        y0 = jnp.broadcast_to(y0, (batch_size(stacked), y0.shape[0]))
    return eqx.filter_vmap(lambda s, y: steady_state(s, omega, y, options, **overrides))(stacked, y0)


def looped(fn: Callable, stacked: AbstractSystem, *args, **kwargs) -> list:
    """``[fn(member, *args, **kwargs) for member in stacked]``: the sequential reference."""
    return [fn(unstack(stacked, i), *args, **kwargs) for i in range(batch_size(stacked))]
