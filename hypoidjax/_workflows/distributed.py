"""Scale-out of batched sweeps over all devices of one process and over several processes.

The parameter axis of a stacked pytree (systems, start guesses, frequencies) is split over a
one-dimensional device mesh ``("batch",)``. Each device runs the vmapped function on its own
slice (the inputs are sharded over the batch axis and the vmapped, jitted function is
partitioned along it, so no device exchanges data inside a solve), and the results are assembled along the
same axis. With several processes (`jax.distributed.initialize`, one program started on every
host) the mesh spans the devices of all processes: each process feeds the slices its own
devices hold and `gather` returns the full result on every process. The batch is padded to a
multiple of the device count with copies of its last member, and the padding is dropped.

See ``docs/distributed.md`` for running it on a cluster.
"""

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.tree_util as jtu
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P


AXIS = "batch"


def batch_mesh(devices=None) -> Mesh:
    """A one-dimensional mesh ``("batch",)`` over `devices` (default: every device of every process)."""
    devices = jax.devices() if devices is None else list(devices)
    return Mesh(np.asarray(devices), (AXIS,))


def _leading(tree) -> int:
    sizes = {np.shape(a)[0] for a in jtu.tree_leaves(tree) if eqx.is_array(a) or isinstance(a, np.ndarray)}
    if len(sizes) != 1:
        raise ValueError(f"`sharded_vmap`: batched arguments have different leading sizes {sorted(sizes)}")
    return sizes.pop()


def _pad(tree, n_to: int):
    def pad(a):
        if not (eqx.is_array(a) or isinstance(a, np.ndarray)):
            return a
        a = np.asarray(a)
        extra = n_to - a.shape[0]
        return a if extra == 0 else np.concatenate([a, np.repeat(a[-1:], extra, axis=0)], axis=0)

    return jtu.tree_map(pad, tree)


def _global(tree, mesh: Mesh):
    """Host arrays (identical on every process) → global arrays sharded over the batch axis."""

    def put(a):
        if not (eqx.is_array(a) or isinstance(a, np.ndarray)):
            return a
        a = np.asarray(a)
        sharding = NamedSharding(mesh, P(AXIS, *([None] * (a.ndim - 1))))
        return jax.make_array_from_callback(a.shape, sharding, lambda idx: a[idx])

    return jtu.tree_map(put, tree)


def gather(tree):
    """Every array of `tree` in full on this process (an all-gather across processes if needed)."""
    if jax.process_count() == 1:
        return jtu.tree_map(lambda a: np.asarray(a) if eqx.is_array(a) else a, tree)
    from jax.experimental import multihost_utils

    arrays, static = eqx.partition(tree, eqx.is_array)
    full = multihost_utils.process_allgather(arrays, tiled=True)
    return eqx.combine(jtu.tree_map(np.asarray, full), static)


def sharded_vmap(fn: Callable, batched, *, mesh: Mesh | None = None, gather_result: bool = True):
    """``vmap(fn)(batched)`` with the batch split over the devices of `mesh`.

    **Arguments:**

    - `fn`: ``member -> pytree`` (e.g. ``lambda s: solve_hbm(s, Ω, hb)``); static fields of
      the result must not depend on the member.
    - `batched`: a pytree whose array leaves share a leading batch axis (a stacked system, or
      a tuple of a stacked system and per-member start guesses). Must be the same on every
      process when several run.
    - `mesh`: a ``("batch",)`` mesh (default [`hypoidjax.batch_mesh`][] over all devices).
    - `gather_result`: return NumPy arrays of the whole batch on every process (default);
      otherwise the global sharded arrays.

    **Returns:** the batched result, equal member by member to ``jax.vmap(fn)(batched)``.
    """
    mesh = batch_mesh() if mesh is None else mesh
    n_dev = mesh.devices.size
    b = _leading(batched)
    padded = _pad(batched, -(-b // n_dev) * n_dev)
    arrays, static = eqx.partition(padded, lambda a: eqx.is_array(a) or isinstance(a, np.ndarray))
    garr = _global(arrays, mesh)

    def local(arr):
        return eqx.filter_vmap(lambda m: fn(eqx.combine(m, static)))(arr)

    out_shape = eqx.filter_eval_shape(local, garr)
    out_static = eqx.filter(out_shape, lambda a: not isinstance(a, jax.ShapeDtypeStruct))

    def local_arrays(arr):
        return eqx.filter(local(arr), eqx.is_array)

    out_shardings = jtu.tree_map(
        lambda a: NamedSharding(mesh, P(AXIS, *([None] * (len(a.shape) - 1)))),
        eqx.filter(out_shape, lambda a: isinstance(a, jax.ShapeDtypeStruct)),
    )
    mapped = jax.jit(local_arrays, out_shardings=out_shardings)
    out = eqx.combine(mapped(garr), out_static)
    if gather_result:
        out = gather(out)
        return jtu.tree_map(lambda a: a[:b] if isinstance(a, np.ndarray) else a, out)
    return out


def initialise_distributed(coordinator: str, num_processes: int, process_id: int, *, local_devices: int | None = None):
    """Join a multi-process run (`jax.distributed.initialize`) with CPU collectives enabled.

    **Arguments:**

    - `coordinator`: ``"host:port"`` of process 0 (reachable from every process).
    - `num_processes`, `process_id`: the run's size and this process's rank (0-based).
    - `local_devices`: CPU devices this process exposes (default: JAX's default).

    Call before any other JAX computation. Accelerator platforms need nothing more; on CPU
    the cross-process collectives use gloo.
    """
    if local_devices is not None:
        jax.config.update("jax_num_cpu_devices", int(local_devices))
    try:
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
    except (AttributeError, ValueError):  # option absent on a platform build without CPU collectives
        pass
    jax.distributed.initialize(coordinator_address=coordinator, num_processes=num_processes, process_id=process_id)
    return {"process_index": jax.process_index(), "process_count": jax.process_count(), "devices": jax.device_count()}


def as_host(tree):
    """Every JAX array of `tree` as a NumPy array (for writing results)."""
    return jtu.tree_map(lambda a: np.asarray(a) if isinstance(a, jnp.ndarray) else a, tree)
