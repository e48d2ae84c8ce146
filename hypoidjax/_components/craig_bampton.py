"""Craig-Bampton component mode synthesis (eqs 7.1-7.4) of any linear FE component.

Split the DOFs into interface (boundary, ``b``) and interior (``i``). The interior motion is the
static response to the interface displacement plus `n_modes` fixed-interface normal modes:

$$\\begin{bmatrix} x_b \\\\ x_i \\end{bmatrix} = \\Psi \\begin{bmatrix} x_b \\\\ \\eta \\end{bmatrix},
\\qquad \\Psi = \\begin{bmatrix} I & 0 \\\\ -K_{ii}^{-1} K_{ib} & \\Phi_i \\end{bmatrix}$$

(eqs 7.1-7.3: the static constraint modes are the interior displacements under unit interface
displacements, ``K_ii x_i + K_ib x_b = 0``). Reduced matrices and loads (7.4a-d):
``M_r = Ψᵀ M Ψ``, ``K_r = Ψᵀ K Ψ``, ``C_r = Ψᵀ C Ψ``, ``F_r = Ψᵀ f``. Modal damping: a ratio
``ζ_k`` on each retained fixed-interface mode adds ``2 ζ_k ω_k`` on its diagonal (the modes are
mass-normalised, so this is the modal damping of the clamped-interface component).

With every interior mode kept the transformation is square and invertible, so the reduced
model is exact.
"""

from collections.abc import Sequence

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._validation import check_int, check_nonnegative
from .beam import generalised_eigh


_arr = lambda a: jnp.asarray(a, float)


class CraigBamptonModel(eqx.Module):
    """A Craig-Bampton reduced component; coordinates ``[x_b (interface), η (modal)]``.

    - `M`, `C`, `K`: reduced matrices ``(n_b + n_modes)`` square.
    - `transform`: ``Ψ`` ``(n_full, n_b + n_modes)`` in the *original* DOF order.
    - `omega`: fixed-interface natural frequencies of the retained modes [rad/s].
    - `interface_dofs`, `interior_dofs`: the partition (static).
    """

    M: Float[Array, "nr nr"]
    C: Float[Array, "nr nr"]
    K: Float[Array, "nr nr"]
    transform: Float[Array, "n nr"]
    omega: Float[Array, " n_modes"]
    interface_dofs: tuple[int, ...] = eqx.field(static=True)
    interior_dofs: tuple[int, ...] = eqx.field(static=True)

    @property
    def n_interface(self) -> int:
        return len(self.interface_dofs)

    @property
    def n_modes(self) -> int:
        return self.omega.shape[0]

    def load(self, f) -> Float[Array, " nr"]:
        """Reduced load ``Ψᵀ f`` (eq 7.4d) of a full-model load vector `f`."""
        return self.transform.T @ _arr(f)

    def expand(self, xr) -> Float[Array, " n"]:
        """Full-model displacements ``Ψ x_r`` (eq 7.1)."""
        return self.transform @ _arr(xr)

    def natural_frequencies(self):
        """Undamped natural frequencies of the reduced model [rad/s] (ascending)."""
        w2, _ = generalised_eigh(self.K, self.M)
        return jnp.sqrt(jnp.clip(w2, 0.0))


def craig_bampton(
    M,
    K,
    interface_dofs: Sequence[int],
    n_modes: int,
    C=None,
    zeta=None,
) -> CraigBamptonModel:
    """Reduce ``(M, C, K)`` to `interface_dofs` plus `n_modes` fixed-interface modes.

    **Arguments:**

    - `M`, `K`: full mass and stiffness (symmetric, ``K_ii`` and ``M_ii`` positive definite:
      the component must be restrained once the interface is fixed) [kg, N/m, ...].
    - `interface_dofs`: the boundary DOFs kept physically (distinct, existing indices).
    - `n_modes`: number of fixed-interface normal modes kept, ``0 <= n_modes <= n_interior``.
    - `C`: optional full damping matrix, projected with ``Ψ`` (eq 7.4c).
    - `zeta`: optional modal damping ratio(s) on the retained modes (scalar or ``(n_modes,)``,
      ≥ 0), added on the modal diagonal as ``2 ζ ω``.

    **Returns:** a [`hypoidjax.CraigBamptonModel`][].
    """
    w = "craig_bampton"
    M, K = _arr(M), _arr(K)
    n = M.shape[0]
    if M.shape != (n, n) or K.shape != (n, n):
        raise ValueError(f"`{w}(K=...)` got shape {K.shape}; expected ({n}, {n}) like M.")
    b = [int(d) for d in interface_dofs]
    if not b or len(set(b)) != len(b) or min(b) < 0 or max(b) >= n:
        raise ValueError(
            f"`{w}(interface_dofs=...)` got {list(interface_dofs)}; expected distinct DOF indices in [0, {n})."
        )
    i = [d for d in range(n) if d not in set(b)]
    n_modes = check_int(w, "n_modes", n_modes, 0)
    if n_modes > len(i):
        raise ValueError(f"`{w}(n_modes=...)` got {n_modes}; expected an integer <= {len(i)} (interior DOFs).")
    bi, ii = np.asarray(b), np.asarray(i)
    nb = len(b)
    # Partitioned order [b, i]; Ψ is built there and its rows put back in the original order.
    perm = np.concatenate([bi, ii])
    Kp, Mp = K[np.ix_(perm, perm)], M[np.ix_(perm, perm)]
    Kii, Kib = Kp[nb:, nb:], Kp[nb:, :nb]
    w2, phi = generalised_eigh(Kii, Mp[nb:, nb:])
    static = -jnp.linalg.solve(Kii, Kib)  # constraint modes (eq 7.3)
    top = jnp.concatenate([jnp.eye(nb), jnp.zeros((nb, n_modes))], axis=1)
    Psi_p = jnp.concatenate([top, jnp.concatenate([static, phi[:, :n_modes]], axis=1)], axis=0)
    omega = jnp.sqrt(jnp.clip(w2[:n_modes], 0.0))
    Mr, Kr = Psi_p.T @ Mp @ Psi_p, Psi_p.T @ Kp @ Psi_p
    Cr = jnp.zeros_like(Mr) if C is None else Psi_p.T @ _arr(C)[np.ix_(perm, perm)] @ Psi_p
    if zeta is not None:
        z = jnp.broadcast_to(_arr(zeta), (n_modes,))
        check_nonnegative(w, "zeta", z)
        Cr = Cr + jnp.diag(jnp.concatenate([jnp.zeros(nb), 2 * z * omega]))
    Psi = Psi_p[np.argsort(perm)]
    sym = lambda a: 0.5 * (a + a.T)
    return CraigBamptonModel(sym(Mr), sym(Cr), sym(Kr), Psi, omega, tuple(b), tuple(i))
