"""Host values onto the device without a compile.

In jax 0.10, `jnp.asarray` of a host value (a Python number, a list, a NumPy array) and
eager indexing of a device array each run a small compiled program, one per shape and dtype,
compiled afresh in every process (5-30 ms each, lowering included). Fifteen of them were
0.27 s of a repeated ``hypoidjax frf ch3-baseline`` whose solve is 0.6 s. `jax.device_put` of a
NumPy array and `numpy.asarray` of a device array compile nothing: the helpers here use them
on the paths a repeated run takes (building a preset, preparing a continuation, recording it).
"""

import jax
import numpy as np


def device_array(x, dtype=float) -> jax.Array:
    """`x` (a number, a sequence, a NumPy array) as a device array of `dtype`, with no compile."""
    return jax.device_put(np.asarray(x, dtype))


def float_array(x) -> jax.Array:
    """`x` as a float64 array: a traced value as `jnp.asarray` makes it, a concrete one with
    `device_array` (an equinox field converter for parameters built eagerly and under `jit`)."""
    import jax.numpy as jnp

    if isinstance(x, jax.core.Tracer):
        return jnp.asarray(x, float)
    if isinstance(x, jax.Array) and x.dtype == np.float64:
        return x
    return device_array(x)


def host_item(x, index=0):
    """``x[index]``: read on the host when `x` is concrete (no eager device program), indexed
    as it is under a transformation (a tracer)."""
    if isinstance(x, jax.core.Tracer):
        return x[index]
    return np.asarray(x)[index]


def array_module(*xs):
    """`numpy` when every one of `xs` is concrete, else `jax.numpy`: unit conversions of
    concrete values then run on the host without an eager device program."""
    import jax.numpy as jnp

    return jnp if any(isinstance(x, jax.core.Tracer) for x in xs) else np
