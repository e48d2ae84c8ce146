"""The propeller shaft and its universal joint as components of a driveline assembly (chapter 7).

- [`hypoidjax.PropshaftComponent`][]: the Craig-Bampton model of the propeller shaft's
  bending (eqs 7.1-7.4, [`hypoidjax.Propshaft.craig_bampton`][]) on its own coordinates
  ``[ux, uy, θx, θy]`` of the pinion-end interface (shaft frame) followed by the
  fixed-interface modal coordinates η (two bending planes; modal damping ratio ζ on every
  retained mode).
- [`hypoidjax.JointComponent`][]: the universal joint of eqs 7.15-7.16
  ([`hypoidjax.UniversalJoint`][]) between the shaft's interface translations and the
  pinion's six coordinates.

**Frames.** The package's pinion frame spins about its local z axis, and the pinion shaft with
its bearings extends along +z from the pinion (the reference node of the support is node 0, the
bearings are at +z). The text's pinion frame (chapter 7) spins about y with the propeller shaft
along -y. The two are related by ``[x, y, z]_text = [x, -z, y]`` (rotations alike): the
joint point ``r_J = (0, 0, L)`` moves by ``(x + L θy, y - L θx)`` and the joint's moments are
``(-L F_y, L F_x)`` about x and y. The shaft's own frame (its z from the far end towards the
pinion, [`hypoidjax.PINION_FROM_SHAFT`][]) has ``x_shaft = x``, ``y_shaft = -y`` in the
package's pinion frame. [`hypoidjax.JointComponent`][] applies this map to the text-frame
matrices of [`hypoidjax.UniversalJoint`][].
"""

import jax.numpy as jnp
import numpy as np

from .._systems.assembly import AbstractComponent
from .craig_bampton import CraigBamptonModel
from .propshaft import UniversalJoint


_arr = lambda a: jnp.asarray(a, float)

#: ``x_joint = JOINT_FROM_PACKAGE @ [ux_s, uy_s, x, y, z, θx, θy, θz]``: the joint element's
#: text-frame coordinates ``[x_s, z_s, x_p, y_p, z_p, θpx, θpy, θpz]`` from the shaft interface
#: translations (shaft frame) and the pinion's coordinates (package frame, spin about z).
JOINT_FROM_PACKAGE = np.zeros((8, 8))
for _row, (_col, _sign) in enumerate(((0, 1), (1, -1), (2, 1), (4, -1), (3, 1), (5, 1), (7, -1), (6, 1))):
    JOINT_FROM_PACKAGE[_row, _col] = _sign


class PropshaftComponent(AbstractComponent):
    """A Craig-Bampton reduced propeller shaft (coordinates: interface ``[ux, uy, θx, θy]``, then η).

    - `model`: the [`hypoidjax.CraigBamptonModel`][] (e.g. ``Propshaft.craig_bampton(n, zeta,
      far_end="pinned")``).
    """

    model: CraigBamptonModel

    @property
    def ndof_local(self) -> int:
        return self.model.M.shape[0]

    @property
    def n_interface(self) -> int:
        return self.model.n_interface

    def mass(self):
        return self.model.M

    def damping(self):
        return self.model.C

    def stiffness(self):
        return self.model.K


class JointComponent(AbstractComponent):
    """The universal joint between the shaft interface and the pinion (eqs 7.15-7.16).

    - `joint`: the [`hypoidjax.UniversalJoint`][] (`kx`, `kz`, `cx`, `cz`, lever `L`; the text's
      x and z are the package's x and y transverse to the pinion axis).

    Local coordinates ``[ux_s, uy_s, x_p, y_p, z_p, θpx, θpy, θpz]``: the shaft interface
    translations in the shaft frame and the pinion's six in the package frame (module
    docstring). Observables: ``joint_force_x``, ``joint_force_y`` [N], the force of the
    shaft on the pinion in the package frame.
    """

    joint: UniversalJoint

    @property
    def ndof_local(self) -> int:
        return 8

    def _matrices(self):
        k, c = self.joint.matrices()
        t = jnp.asarray(JOINT_FROM_PACKAGE)
        return t.T @ k @ t, t.T @ c @ t

    def stiffness(self):
        return self._matrices()[0]

    def damping(self):
        return self._matrices()[1]

    def observables(self, t, q, v, omega):
        del t, omega
        x = jnp.asarray(JOINT_FROM_PACKAGE) @ q
        xv = jnp.asarray(JOINT_FROM_PACKAGE) @ v
        fs, _ = self.joint.forces(x[:2], x[2:], xv[:2], xv[2:])
        # -fs is the force on the pinion in the text frame: (F_x, F_z)_text = (F_x, F_y)_package
        return {"joint_force_x": -fs[0], "joint_force_y": -fs[1]}
