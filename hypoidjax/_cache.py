"""Persistent JAX compilation cache: a second run of the same computation pays no compile.

[`hypoidjax.enable_compilation_cache`][] points JAX's persistent cache at a user-level
directory (default ``~/.cache/hypoidjax/jax``, or ``$HYPOIDJAX_CACHE_DIR``), lowers the
thresholds so that CPU entries (compiled in seconds, a few MB) are stored, and checks at once
whether this machine reuses entries: a tiny probe computation is compiled through the cache;
when its entry exists from an earlier process but is compiled again, the jax/jaxlib/CPU
combination rejects cached executables and the status says so. ``HYPOIDJAX_NO_CACHE=1`` or
``path=False`` leaves the cache off. [`hypoidjax.cache_status`][] reports the hits and
writes seen so far (from ``jax.monitoring`` events).
"""

import os
import pathlib
import time

import jax
import jax.numpy as jnp


_EVENTS = {
    "/jax/compilation_cache/compile_requests_use_cache": "requests",
    "/jax/compilation_cache/cache_hits": "hits",
    "/jax/compilation_cache/cache_misses": "writes",
}
_COUNTS = {"requests": 0, "hits": 0, "writes": 0}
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
        return sum(1 for p in path.iterdir() if p.is_file())
    except OSError:
        return 0


def _probe() -> dict:
    """Compile a fixed tiny function through the cache; was it read back?"""
    before = dict(_COUNTS)
    old = jax.config.jax_persistent_cache_min_compile_time_secs
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    try:
        jax.jit(lambda x: jnp.cos(x) * 3.0 + 0.25).lower(jnp.zeros(7)).compile()
    finally:
        jax.config.update("jax_persistent_cache_min_compile_time_secs", old)
    return {k: _COUNTS[k] - before[k] for k in _COUNTS}


def enable_compilation_cache(path=None) -> dict:
    """Turn on the persistent compilation cache and report whether entries are reused.

    **Arguments:**

    - `path`: cache directory (default [`default_cache_dir`][]); ``False`` turns the cache
      off, as does the environment variable ``HYPOIDJAX_NO_CACHE=1``.

    **Returns:** a dict: `enabled`, `path`, `entries` (files found), `reused` (``True`` when
    the probe entry was read back, ``False`` when an existing entry was compiled again,
    ``None`` on the first run in an empty directory) and a one-line `message`.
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
    probe = _probe()
    probe_s = time.perf_counter() - t0
    if probe["hits"]:
        reused, msg = True, f"cache at {d}: {entries} entries, reused"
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
