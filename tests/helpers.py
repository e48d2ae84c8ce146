"""Reference systems and finite-difference checks shared by the tests."""

import jax.numpy as jnp
import numpy as np


def finite_difference_jacobian(fn, x, eps=None):
    """Central-difference Jacobian of `fn` (flattened) at `x` (x64)."""
    x = np.asarray(x, float)
    eps = eps or np.sqrt(np.finfo(float).eps) * max(1.0, np.max(np.abs(x)))
    f0 = np.asarray(fn(jnp.asarray(x))).ravel()
    jac = np.zeros((f0.size, x.size))
    for k in range(x.size):
        dx = np.zeros(x.size)
        dx[k] = eps
        fp = np.asarray(fn(jnp.asarray(x + dx.reshape(x.shape)))).ravel()
        fm = np.asarray(fn(jnp.asarray(x - dx.reshape(x.shape)))).ravel()
        jac[:, k] = (fp - fm) / (2 * eps)
    return jac


def two_dof_linear():
    import hypoidjax as hj

    m = np.diag([1.0, 2.0])
    k = np.array([[3.0, -1.0], [-1.0, 1.5]])
    c = 0.02 * m + 0.01 * k
    return hj.LinearSystem(m, c, k, [1.0, 0.0], [0.0, 0.5], [0.2, 0.0])
