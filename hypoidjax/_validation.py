"""Input checks shared by every component and solver.

Checks run eagerly (``ValueError`` naming the field, the value and what was expected) when the
value is concrete, and as `equinox.error_if` runtime errors when it is traced under `jit`,
`vmap` or `grad`, so a sweep over stacked modules is still guarded.
"""

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np


def _is_concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


def _fmt(x) -> str:
    a = np.asarray(x)
    if a.ndim == 0:
        return repr(a.item())
    return np.array2string(a, precision=6, threshold=8)


def check_array(
    where: str,
    name: str,
    value,
    predicate: Callable,
    expected: str,
):
    """Return `value` after checking `predicate(value)` holds elementwise.

    **Arguments:**

    - `where`: the call being checked, e.g. ``"TorsionalGearPair"``.
    - `name`: the field name.
    - `value`: the array (concrete or traced).
    - `predicate`: a function returning a boolean array, ``True`` where the value is good.
    - `expected`: human-readable expectation, e.g. ``"a finite number > 0"``.
    """
    if _is_concrete(value):
        arr = np.asarray(value)
        ok = np.asarray(predicate(arr))
        if not bool(np.all(ok)):
            raise ValueError(f"`{where}({name}=...)` got {_fmt(arr)}; expected {expected}.")
        return value
    ok = jnp.all(predicate(value))
    return eqx.error_if(value, ~ok, f"`{where}({name}=...)`: expected {expected}.")


def finite(x):
    return np.isfinite(x) if isinstance(x, np.ndarray) else jnp.isfinite(x)


def check_finite(where, name, value):
    return check_array(where, name, value, finite, "finite values")


def check_positive(where, name, value):
    return check_array(where, name, value, lambda a: finite(a) & (a > 0), "a finite number > 0")


def check_nonnegative(where, name, value):
    return check_array(where, name, value, lambda a: finite(a) & (a >= 0), "a finite number >= 0")


def check_int(where: str, name: str, value, minimum: int, expected: str | None = None) -> int:
    """Static integer options (harmonic count, samples, sub-harmonic order...)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"`{where}({name}=...)` got {value!r}; expected an integer >= {minimum}.")
    if value < minimum:
        raise ValueError(f"`{where}({name}=...)` got {value!r}; expected {expected or f'an integer >= {minimum}'}.")
    return int(value)


def check_frequency(where: str, value, name: str = "omega"):
    """Return `value` after checking that every excitation frequency in it is finite and > 0.

    Checked only where `value` is concrete (a call from Python, the usual case): inside a
    trace (`jit`, `vmap`, `grad` of the caller) it passes through unchecked, because a runtime
    check is a host callback, which keeps the compiled program out of the program store. Why
    refuse rather than run: at Ω < 0 the harmonic balance converges to a solution of the
    time-reversed, anti-damped problem, and Ω = 0 has no period.
    """
    if not _is_concrete(value):
        return value
    arr = np.asarray(value)
    bad = np.argwhere(~(np.isfinite(arr) & (arr > 0)))
    if len(bad):  # (k, ndim): a 0-d array has shape (1, 0) when it is bad
        at = "" if arr.ndim == 0 else f" (entry {bad[0].tolist()} of shape {arr.shape})"
        raise ValueError(f"`{where}({name}=...)` got {_fmt(arr[tuple(bad[0])])}{at}; expected a finite frequency > 0.")
    return value


def check_dof(where: str, dof, ndof: int) -> int:
    """A static DOF index ``0 <= dof < ndof`` (JAX would clamp one past the end silently)."""
    if isinstance(dof, bool) or not isinstance(dof, (int, np.integer)) or not 0 <= dof < ndof:
        raise ValueError(f"`{where}(dof={dof!r})`: expected 0 <= dof < ndof = {ndof}.")
    return int(dof)
