"""Persistent JAX compilation cache: a second run of the same computation pays no compile.

[`hypoidjax.enable_compilation_cache`][] points JAX's persistent cache at a user-level
directory (default ``~/.cache/hypoidjax/jax``, or ``$HYPOIDJAX_CACHE_DIR``), lowers the
thresholds so that CPU entries (compiled in seconds, a few MB) are stored, and checks at once
whether this machine reuses entries: a tiny probe computation is compiled through the cache;
when its entry exists from an earlier process but is compiled again, the jax/jaxlib/CPU
combination rejects cached executables and the status says so. A positive verdict is kept
(``probe.json``, keyed by the jax and jaxlib versions and the machine), so later runs skip it.
``HYPOIDJAX_NO_CACHE=1`` or ``path=False`` leaves the cache off. [`hypoidjax.cache_status`][]
reports the hits and writes seen so far (from ``jax.monitoring`` events).

With the cache on, the continuation's start guess, loop and bifurcation locator are also stored
as compiled programs (XLA executables, in ``programs/`` of the cache directory), so that a
later process of the same package version on the same machine skips the Python trace, the
lowering and the cache lookup as well (`compiled_program`), and the presets' build-time
constants (shaft condensations, bearing operating points, spectra: seconds of small eager
computations) are stored as values (`stored_value`, in ``values/``).
"""

import os
import pathlib
import threading
import time

import jax
import jax.numpy as jnp


_EVENTS = {
    "/jax/compilation_cache/compile_requests_use_cache": "requests",
    "/jax/compilation_cache/cache_hits": "hits",
    "/jax/compilation_cache/cache_misses": "writes",
}
_COUNTS = {
    "requests": 0,
    "hits": 0,
    "writes": 0,
    "programs_read": 0,
    "programs_written": 0,
    "values_read": 0,
    "values_written": 0,
}
_STATE: dict = {"enabled": False, "path": None, "listening": False}

#: Computations compiling faster than this are not stored (eager primitives, tiny helpers).
MIN_COMPILE_SECONDS = 0.05


def _listener(event: str, **_kw) -> None:
    key = _EVENTS.get(event)
    if key is not None:
        _COUNTS[key] += 1


def default_cache_dir() -> pathlib.Path:
    """``$HYPOIDJAX_CACHE_DIR`` or ``~/.cache/hypoidjax/jax``."""
    env = os.environ.get("HYPOIDJAX_CACHE_DIR")
    return pathlib.Path(env).expanduser() if env else pathlib.Path.home() / ".cache" / "hypoidjax" / "jax"


def _entries(path: pathlib.Path) -> int:
    try:
        return sum(1 for p in path.iterdir() if p.is_file() and p.name != _VERDICT_FILE)
    except OSError:
        return 0


def _probe() -> dict:
    """Compile a fixed tiny function through the cache; was it read back?"""
    before = dict(_COUNTS)
    old = jax.config.jax_persistent_cache_min_compile_time_secs
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    try:
        jax.jit(lambda x: jnp.cos(x) * 3.0 + 0.25).lower(jax.ShapeDtypeStruct((7,), jnp.float64)).compile()
    finally:
        jax.config.update("jax_persistent_cache_min_compile_time_secs", old)
    return {k: _COUNTS[k] - before[k] for k in _COUNTS}


#: The probe's verdict, once positive: `_reuse_key` -> reused.
_VERDICT_FILE = "probe.json"


def _reuse_key() -> str:
    """What decides whether cached executables are reused: jax, jaxlib and the machine."""
    import jaxlib

    return f"jax {jax.__version__} jaxlib {jaxlib.__version__} {_machine()}"


def _known_reuse(d: pathlib.Path) -> bool:
    """Whether an earlier run's probe was read back from `d` with this jax, jaxlib and machine.

    The probe's compile and lookup (about 0.07 s, a tenth of a repeated ``hypoidjax frf
    ch3-baseline``) are then skipped: reuse is a property of that combination, which the key
    pins. A negative or unknown result is never recorded, so those runs probe again.
    """
    import json

    try:
        return json.loads((d / _VERDICT_FILE).read_text()).get("key") == _reuse_key()
    except (OSError, ValueError, AttributeError):
        return False


def _record_reuse(d: pathlib.Path) -> None:
    import json

    try:
        (d / _VERDICT_FILE).write_text(json.dumps({"key": _reuse_key(), "reused": True}))
    except OSError:
        pass


def enable_compilation_cache(path=None) -> dict:
    """Turn on the persistent compilation cache and report whether entries are reused.

    **Arguments:**

    - `path`: cache directory (default [`default_cache_dir`][]); ``False`` turns the cache
      off, as does the environment variable ``HYPOIDJAX_NO_CACHE=1``.

    **Returns:** a dict: `enabled`, `path`, `entries` (files found), `reused` (``True`` when
    the probe entry was read back, now or by an earlier run with the same jax, jaxlib and
    machine, which is then not probed again; ``False`` when an existing entry was compiled
    again, ``None`` on the first run in an empty directory), `probe_s` and a one-line
    `message`.
    """
    if path is False or os.environ.get("HYPOIDJAX_NO_CACHE", "") not in ("", "0"):
        _STATE.update(enabled=False, path=None)
        why = "path=False" if path is False else "HYPOIDJAX_NO_CACHE is set"
        return {"enabled": False, "path": None, "entries": 0, "reused": None, "message": f"cache off ({why})"}
    d = pathlib.Path(path).expanduser() if path is not None else default_cache_dir()
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        return {"enabled": False, "path": str(d), "entries": 0, "reused": None, "message": f"cache off: {err}"}
    if not _STATE["listening"]:
        jax.monitoring.register_event_listener(_listener)
        _STATE["listening"] = True
    entries = _entries(d)
    jax.config.update("jax_compilation_cache_dir", str(d))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_SECONDS)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
    try:  # a compile before this call fixes "cache unused" for the process; forget it
        from jax._src import compilation_cache

        compilation_cache.reset_cache()
    except (ImportError, AttributeError):
        pass
    t0 = time.perf_counter()
    verdict = _known_reuse(d)
    probe = None if verdict else _probe()
    probe_s = time.perf_counter() - t0
    if verdict:
        reused, msg = True, f"cache at {d}: {entries} entries, reused (the probe was read back in an earlier run)"
    elif probe["hits"]:
        reused, msg = True, f"cache at {d}: {entries} entries, reused"
        _record_reuse(d)
    elif probe["requests"] == 0:
        reused, msg = False, f"cache at {d}: this jax does not use the persistent cache on {jax.default_backend()}"
    elif entries:
        reused = False
        msg = (
            f"cache at {d}: {entries} entries but the probe was compiled again: this jax/CPU combination "
            "rejects cached executables (or the entries come from another jax version); runs will recompile"
        )
    else:
        reused, msg = None, f"cache at {d}: empty, entries are being written"
    _STATE.update(enabled=True, path=str(d))
    return {"enabled": True, "path": str(d), "entries": entries, "reused": reused, "probe_s": probe_s, "message": msg}


def cache_status() -> dict:
    """Hits and writes of the persistent cache in this process so far (and where it is)."""
    out = {"enabled": _STATE["enabled"], "path": _STATE["path"], **_COUNTS}
    out["entries"] = _entries(pathlib.Path(_STATE["path"])) if _STATE["path"] else 0
    return out


# The persistent cache stores compiled executables, but a new process must still trace and lower
# the Python program (several seconds for a branch with stability and the bifurcation locator)
# before it can look one up. With the cache on, `compiled_program` also stores the compiled
# executable itself under a key of everything that shapes it: the static part of the arguments,
# the shapes and dtypes of their arrays, the versions of jax and the libraries traced into it,
# the source of this package, and the machine (backend, device kind, XLA flags, CPU model and
# instruction sets: an executable is machine code for this CPU). A later process deserialises
# it and runs it. Arguments holding a class or a
# function from outside this package (a user's system) are never stored: their source is not in
# the key, so they are traced as usual.

_TRUSTED = frozenset(
    "hypoidjax equinox jax jaxlib jaxtyping numpy optimistix lineax diffrax optax "
    "builtins collections functools types typing enum copyreg _operator".split()
)
_PROGRAMS: dict = {}
_SOURCE_HASH: list = []


class _Slot:
    """Stands for an array leaf in a stored output template."""


class _ForeignCode(Exception):
    pass


class _KeyPickler:
    """Pickles the static part of the arguments; refuses classes and functions from outside `_TRUSTED`."""

    def __init__(self):
        import io
        import pickle

        buf = io.BytesIO()

        class P(pickle.Pickler):
            def reducer_override(self, obj):
                for o in (obj, type(obj)):
                    mod = getattr(o, "__module__", None) if isinstance(o, type) or callable(o) else None
                    if mod is not None and mod.split(".", 1)[0] not in _TRUSTED:
                        raise _ForeignCode(mod)
                return NotImplemented

        self.buf, self.pickler = buf, P(buf, protocol=4)

    def dumps(self, obj) -> bytes:
        self.pickler.dump(obj)
        return self.buf.getvalue()


def _source_hash() -> str:
    """SHA-256 of this package's Python sources and the versions of what they trace."""
    if not _SOURCE_HASH:
        import hashlib
        from importlib import metadata

        h = hashlib.sha256()
        root = pathlib.Path(__file__).parent
        for p in sorted(root.rglob("*.py")):
            h.update(str(p.relative_to(root)).encode())
            h.update(p.read_bytes())
        for dist in ("jax", "jaxlib", "equinox", "optimistix", "lineax", "diffrax", "numpy"):
            try:
                h.update(f"{dist}={metadata.version(dist)}".encode())
            except metadata.PackageNotFoundError:
                h.update(dist.encode())
        h.update(f"{jax.default_backend()} x64={jax.config.jax_enable_x64}".encode())
        h.update(_machine().encode())
        _SOURCE_HASH.append(h.hexdigest())
    return _SOURCE_HASH[0]


def _machine() -> str:
    """The platform, device kind, XLA flags and CPU (model, instruction sets) executables are built for."""
    import platform

    dev = jax.devices()[0]
    cpu = ""
    try:
        with open("/proc/cpuinfo") as f:
            cpu = "".join(sorted({ln for ln in f if ln.startswith(("model name", "flags", "Features"))}))
    except OSError:
        pass
    flags = os.environ.get("XLA_FLAGS", "")  # e.g. the optimisation level the tests compile at
    return f"{platform.machine()} {platform.processor()} {dev.platform} {dev.device_kind} {flags} {cpu}"


def _program_key(name: str, args) -> str | None:
    """Key of `args` for program `name`, or None when they hold code from outside the package."""
    import hashlib

    import equinox as eqx

    dyn, static = eqx.partition(args, eqx.is_array)
    leaves = jax.tree_util.tree_leaves(dyn)
    avals = [(tuple(x.shape), str(x.dtype), bool(getattr(x, "weak_type", False))) for x in leaves]
    try:
        blob = _KeyPickler().dumps((name, static, avals))
    except _ForeignCode:
        return None
    except Exception:  # anything unpicklable (a lambda, a closure): not stored
        return None
    return hashlib.sha256(_source_hash().encode() + blob).hexdigest()[:40]


def _write_blob(path: pathlib.Path, blob: bytes) -> None:
    """Write a store entry atomically (its folder created; no partial file on failure)."""
    from .io.writers import atomic_write

    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, lambda f: f.write(blob), binary=True)


#: The program store keeps at most this many bytes (``$HYPOIDJAX_PROGRAMS_MAX_MB`` overrides):
#: every package version writes its own executables (1-11 MB each), so the least recently used
#: are removed once it is full.
PROGRAMS_MAX_BYTES = 1 << 30


def _prune(folder: pathlib.Path, keep: pathlib.Path) -> None:
    """Remove the least recently used entries of `folder` (by modification time, which a read
    refreshes) until it holds at most 3/4 of its limit; `keep` (just written) stays."""
    env = os.environ.get("HYPOIDJAX_PROGRAMS_MAX_MB")
    limit = int(float(env) * (1 << 20)) if env else PROGRAMS_MAX_BYTES
    try:
        files = [(p.stat().st_mtime, p.stat().st_size, p) for p in folder.iterdir() if p.is_file()]
    except OSError:
        return
    total = sum(size for _, size, _ in files)
    if total <= limit:
        return
    for _, size, p in sorted(files, key=lambda f: f[0]):
        if total <= 0.75 * limit:
            break
        if p != keep:
            try:
                p.unlink()
                total -= size
            except OSError:
                pass


def _private_hooks() -> bool:
    """Whether this jax has the two internals the executable store needs (see `compiled_program`)."""
    try:
        from jax._src import compilation_cache
        from jax._src.lax import linalg
    except ImportError:
        return False
    return hasattr(linalg, "initialize_lapack") and hasattr(compilation_cache, "_cache_used")


_FRESH = {"lock": threading.Lock(), "active": 0, "used": False}


def _fresh_compile(lowered):
    """`lowered.compile()` without reading JAX's persistent cache.

    jaxlib 0.10.2 re-serialises an executable read from the persistent cache into one that
    fails in another process (``Function broadcast_select_fusion.5 not found``): a stored
    executable must come from a compile. The cache stays off while any such compile runs (a
    count, so that compiles in two threads do not switch it back on under each other).
    """
    from jax._src import compilation_cache

    with _FRESH["lock"]:
        if _FRESH["active"] == 0:
            compilation_cache.is_cache_used(jax.devices()[0].client)  # settle the once-per-process check
            _FRESH["used"] = compilation_cache._cache_used
            compilation_cache._cache_used = False
        _FRESH["active"] += 1
    try:
        return lowered.compile()
    finally:
        with _FRESH["lock"]:
            _FRESH["active"] -= 1
            if _FRESH["active"] == 0:
                compilation_cache._cache_used = _FRESH["used"]


def _storable(lowered) -> bool:
    """Whether a lowered program can be stored: no host callbacks, no effects (see `_executable_blob`)."""
    args = getattr(getattr(lowered, "_lowering", None), "compile_args", None)
    if not isinstance(args, dict):
        return True  # unknown: compile fresh, `_executable_blob` decides
    return not any(args.get(k) for k in ("host_callbacks", "keepalive", "ordered_effects", "unordered_effects"))


def _executable_blob(compiled) -> bytes | None:
    """The pickled XLA executable of `compiled` (of flat array arguments), or None when it
    cannot be reloaded in another process: host callbacks (an `eqx.error_if` in a component)
    and effects refer to this process's Python objects."""
    import pickle

    from jax.experimental import serialize_executable

    unloaded = getattr(compiled._executable, "_unloaded_executable", None)
    if unloaded is None or unloaded.host_callbacks or unloaded.keepalive:
        return None
    if unloaded.ordered_effects or unloaded.unordered_effects:
        return None
    try:
        return pickle.dumps(serialize_executable.serialize(compiled), protocol=4)
    except Exception:  # e.g. hoisted constants (`NotImplementedError` in this jax)
        return None


def _scipy_lapack_tables() -> None:
    """Load scipy's two Cython tables of BLAS/LAPACK function pointers, without `scipy.linalg`.

    jaxlib takes its CPU LAPACK kernels from ``scipy.linalg.cython_blas`` and
    ``scipy.linalg.cython_lapack``. Importing them by name first imports the package
    `scipy.linalg`, 0.3-0.4 s of a repeated ``hypoidjax frf ch3-baseline`` (about 3 s), while
    the two extension modules themselves load in 5 ms. They are loaded here from their files
    under their own names (a later ``import scipy.linalg`` finds and keeps them); if anything
    differs from this layout nothing is loaded and jaxlib imports them as usual.
    """
    import importlib.machinery
    import importlib.util
    import sys

    try:
        import scipy

        folder = pathlib.Path(scipy.__path__[0]) / "linalg"
        for name in ("cython_blas", "cython_lapack"):
            full = f"scipy.linalg.{name}"
            if full in sys.modules:
                continue
            path = next(
                (
                    folder / (name + s)
                    for s in importlib.machinery.EXTENSION_SUFFIXES
                    if (folder / (name + s)).is_file()
                ),
                None,
            )
            spec = importlib.util.spec_from_file_location(full, path) if path is not None else None
            if spec is None or spec.loader is None:
                return
            module = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(module)
            sys.modules[full] = module
    except Exception:  # another layout or loader: jaxlib imports them itself
        return


def _load_executable(blob: bytes):
    """The executable of `_executable_blob`, loaded.

    jaxlib's LAPACK kernels are loaded first, as lowering a linear solve or an eigenproblem
    would: an executable that was not lowered in this process finds their function pointers
    unset and crashes the process at its first call (measured: a segmentation fault in the ch3
    continuation loop). Their tables come from `_scipy_lapack_tables`.
    """
    import pickle

    from jax._src.lax import linalg
    from jax.experimental import serialize_executable

    _scipy_lapack_tables()
    linalg.initialize_lapack()
    payload, in_tree, out_tree = pickle.loads(blob)
    return serialize_executable.deserialize_and_load(payload, in_tree, out_tree)


def compiled_program(fn, args: tuple, name: str, *, ahead: bool = True):
    """`fn` (an `eqx.filter_jit` function) compiled for `args`, through the program store when on.

    A stored program is the XLA executable itself, compiled for the arrays of `args`, pickled
    with the template of its output: a hit deserialises it and runs, with no trace, no lowering
    and no lookup in the persistent cache. Programs whose executables refer to this process
    (host callbacks) are compiled and not stored.

    Where the store cannot serve (off, or arguments that cannot be keyed), `fn` is compiled
    ahead of time for `args` (`ahead`, so that a caller can time the compile apart from the
    run) or, with ``ahead=False``, returned as it is (its compiles cached in this process).

    **Returns:** ``(call, stored)``: `call(*args_like)` runs the compiled program on arguments of
    the same structure; `stored` is ``"hit"`` (read back, no trace), ``"written"``, or ``None``
    (the store is off, the arguments cannot be keyed or the executable cannot be stored).
    """
    import pickle

    import equinox as eqx

    if any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(args)):
        return fn, None  # under a transformation (a vmap over systems): the jitted function itself
    key = _program_key(name, args) if _STATE["enabled"] and _private_hooks() else None
    if key is None:
        return (fn.lower(*args).compile() if ahead else fn), None
    if key in _PROGRAMS:
        return _PROGRAMS[key], "hit"
    path = pathlib.Path(_STATE["path"]) / "programs" / f"{name}-{key}.xla"
    try:
        blob, template = pickle.loads(path.read_bytes())
        compiled = _load_executable(blob)
        stored = "hit"
        try:
            os.utime(path)  # recently used: the last to be pruned
        except OSError:
            pass
    except Exception:  # absent, truncated, from another jaxlib: compile it
        dyn, static = eqx.partition(args, eqx.is_array)
        leaves, treedef = jax.tree_util.tree_flatten(dyn)
        box = {}

        def flat(*lv):
            out = fn(*eqx.combine(jax.tree_util.tree_unflatten(treedef, lv), static))
            box["template"] = jax.tree_util.tree_map(lambda x: _Slot() if eqx.is_array(x) else x, out)
            return [x for x in jax.tree_util.tree_leaves(out) if eqx.is_array(x)]

        lowered = jax.jit(flat).lower(*leaves)
        if _storable(lowered):
            compiled = _fresh_compile(lowered)
            blob = _executable_blob(compiled)
        else:  # a program that cannot be stored goes through JAX's persistent cache as usual
            compiled, blob = lowered.compile(), None
        template = box["template"]
        stored = None
        if blob is not None:
            try:
                _write_blob(path, pickle.dumps((blob, template), protocol=4))
                stored = "written"
                _prune(path.parent, path)
            except Exception:  # an unwritable cache or an unpicklable template: run it unstored
                pass

    def call(*a):
        lv = jax.tree_util.tree_leaves(eqx.filter(a, eqx.is_array))
        it = iter(compiled(*lv))
        slot = lambda x: isinstance(x, _Slot)
        return jax.tree_util.tree_map(lambda x: next(it) if slot(x) else x, template, is_leaf=slot)

    _PROGRAMS[key] = call
    if stored is not None:
        _COUNTS["programs_read" if stored == "hit" else "programs_written"] += 1
    return call, stored


_VALUES: dict = {}


def _value_key(name: str, args, kwargs) -> str | None:
    """Key of concrete `args`/`kwargs` for value `name` (array contents included), or None."""
    import hashlib

    import equinox as eqx
    import numpy as np

    dyn, static = eqx.partition((args, kwargs), eqx.is_array)
    leaves = jax.tree_util.tree_leaves(dyn)
    if any(isinstance(x, jax.core.Tracer) for x in leaves):
        return None
    h = hashlib.sha256(_source_hash().encode())
    try:
        h.update(_KeyPickler().dumps((name, static)))
    except Exception:  # foreign code, a lambda, a closure: not stored
        return None
    for x in leaves:
        a = np.asarray(x)
        h.update(f"{a.shape}{a.dtype}".encode())
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()[:40]


def stored_value(fn, args: tuple = (), name: str | None = None, kwargs: dict | None = None):
    """``fn(*args, **kwargs)``, read back when this or an earlier process computed it.

    For build-time constants of concrete inputs (a preset system): with the cache on, the
    result is pickled under a key of the package source, the library versions, the static
    arguments and the contents of the array arguments, and a later call with the same key
    unpickles it instead of running `fn`. Called under a trace, with the cache off, or with
    arguments holding code from outside the package, it simply calls `fn`. A result that
    cannot be pickled is returned unstored.
    """
    import pickle

    kwargs = kwargs or {}
    name = name or f"{fn.__module__}.{fn.__qualname__}"
    key = _value_key(name, args, kwargs) if _STATE["enabled"] else None
    if key is None:
        return fn(*args, **kwargs)
    if key in _VALUES:
        return _VALUES[key]
    path = pathlib.Path(_STATE["path"]) / "values" / f"{name.rsplit('.', 1)[-1]}-{key}.pkl"
    try:
        value = pickle.loads(path.read_bytes())
        _COUNTS["values_read"] += 1
    except Exception:  # absent, truncated, from another version: compute it
        value = fn(*args, **kwargs)
        try:
            blob = pickle.dumps(value, protocol=4)
            _write_blob(path, blob)
            _COUNTS["values_written"] += 1
            # What later processes will read (pickling drops e.g. weak types, which are part of
            # a stored program's key): the same value from the first run on.
            value = pickle.loads(blob)
        except Exception:  # unpicklable or unwritable: return it unstored
            pass
    _VALUES[key] = value
    return value


def stored(fn):
    """Decorator: calls of `fn` go through [`stored_value`][hypoidjax._cache.stored_value]."""
    import functools

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        return stored_value(fn, args, None, kwargs)

    return wrapper


_SHAPES: dict = {}


def eval_shape_memo(fn, *args):
    """`equinox.filter_eval_shape` of ``fn(*args)``, memoised in this process.

    An abstract evaluation sees only the arguments' tree structure (static fields included),
    the shapes and dtypes of their arrays and the values of their other leaves, so those are
    the key, with `fn` (a module-level function: a new lambda per call is a new key). Tracing
    the rotor's linear structure to learn its size took 0.1-0.2 s on every continuation call.
    Arguments whose static parts cannot be hashed are evaluated every time.
    """
    import equinox as eqx

    leaves, treedef = jax.tree_util.tree_flatten(args)
    parts = tuple(("a", x.shape, str(x.dtype)) if eqx.is_array(x) else ("v", x) for x in leaves)
    try:
        key = (fn, treedef, parts)
        hash(key)
    except TypeError:
        return eqx.filter_eval_shape(fn, *args)
    if key not in _SHAPES:
        _SHAPES[key] = eqx.filter_eval_shape(fn, *args)
    return _SHAPES[key]
