"""Physics shared by components and systems (kept below both layers)."""

import jax.numpy as jnp


def backlash(x, b=1.0):
    """Backlash (dead-zone) function ``f(x) = x - b (x > b), 0 (|x| <= b), x + b (x < -b)`` (eq 5.19)."""
    return x - jnp.clip(x, -b, b)
