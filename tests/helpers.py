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


def flow_monodromy(system, y0, omega, period, eps=1e-6, rtol=1e-11):
    """Monodromy by central differences of the exact period map (diffrax Dopri8).

    Independent of the HBM/Magnus machinery: it contains every kink and jump of the flow.
    """
    import diffrax as dfx
    import equinox as eqx
    import jax

    @eqx.filter_jit
    def period_map(system, ys, omega):
        term = dfx.ODETerm(lambda t, y, w: system.vector_field(t, y, w))

        def one(y):
            sol = dfx.diffeqsolve(
                term,
                dfx.Dopri8(),
                0.0,
                period,
                period / 200,
                y,
                args=omega,
                stepsize_controller=dfx.PIDController(rtol=rtol, atol=rtol),
                max_steps=100_000,
            )
            return sol.ys[-1]

        return jax.vmap(one)(ys)

    m = y0.shape[0]
    e = jnp.eye(m)
    out = np.asarray(period_map(system, jnp.concatenate([y0 + eps * e, y0 - eps * e]), jnp.asarray(omega)))
    return ((out[:m] - out[m:]) / (2 * eps)).T
