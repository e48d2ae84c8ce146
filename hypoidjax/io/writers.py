"""Result writers shared by the CLI and the studies: atomic CSV/JSON/text files and output folders.

Every writer goes through a temporary file in the destination folder followed by `os.replace`,
so a reader (or a crash) never sees a half-written file: the old file stays until the new one
is complete. Failures raise [`hypoidjax.io.OutputError`][] (an `OSError`) whose one-line
message names the path.
"""

import csv
import io
import json
import math
import os
import pathlib
import tempfile
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np


__all__ = [
    "OutputError",
    "atomic_write",
    "check_output_dir",
    "prepare_output_dir",
    "read_csv",
    "to_jsonable",
    "write_csv",
    "write_json",
    "write_text",
]


class OutputError(OSError):
    """An output path that cannot be created or written; ``str(e)`` is one line naming it."""


def _describe(e: OSError) -> str:
    return e.strerror or e.__class__.__name__


def check_output_dir(path) -> pathlib.Path:
    """Check, without creating anything, that the output folder `path` could be created and written.

    For the first check of a command, before its inputs are even loaded: `path` must be a
    folder or not exist, and its nearest existing ancestor a writable folder.
    [`hypoidjax.io.prepare_output_dir`][] then creates it and test-writes a file.

    **Raises:** [`hypoidjax.io.OutputError`][] naming the path.
    """
    p = pathlib.Path(path).expanduser()
    if p.exists() and not p.is_dir():
        raise OutputError(f"output folder '{p}' is an existing file, not a folder")
    ancestor = p
    while not ancestor.exists():
        if ancestor.parent == ancestor:
            break
        ancestor = ancestor.parent
    if ancestor.exists() and not ancestor.is_dir():
        raise OutputError(f"cannot create output folder '{p}': '{ancestor}' is a file")
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise OutputError(f"cannot write to output folder '{p}': '{ancestor}' is not writable")
    return p


def prepare_output_dir(path) -> pathlib.Path:
    """Create the output folder `path` (and parents) and check that files can be written there.

    Call it before any computation, so a bad `--out` fails in a second instead of after the run.

    **Returns:** the folder as a `pathlib.Path`.

    **Raises:** [`hypoidjax.io.OutputError`][] naming the path when it is a file, cannot be
    created, or is not writable.
    """
    p = pathlib.Path(path).expanduser()
    if p.exists() and not p.is_dir():
        raise OutputError(f"output folder '{p}' is an existing file, not a folder")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(f"cannot create output folder '{p}': {_describe(e)}") from None
    try:
        fd, probe = tempfile.mkstemp(prefix=".write-test-", dir=p)
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise OutputError(f"cannot write to output folder '{p}': {_describe(e)}") from None
    return p


def atomic_write(path, write, *, binary: bool = False) -> pathlib.Path:
    """Call `write(file)` on a temporary file next to `path`, then rename it onto `path`.

    The file is text (UTF-8, no newline translation) unless `binary`. Raises
    [`hypoidjax.io.OutputError`][] naming `path` on failure, leaving no temporary file behind.
    """
    p = pathlib.Path(path)
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
        with os.fdopen(fd, "wb") if binary else os.fdopen(fd, "w", newline="", encoding="utf-8") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, p)
        tmp = None
    except OSError as e:
        raise OutputError(f"cannot write '{p}': {_describe(e)}") from None
    finally:
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)
    return p


def write_text(path, text: str) -> pathlib.Path:
    """Write `text` to `path` atomically."""
    return atomic_write(path, lambda f: f.write(text))


def to_jsonable(obj: Any) -> Any:
    """`obj` with NumPy/JAX scalars and arrays, paths and tuples turned into JSON types.

    Non-finite floats become ``null`` (JSON has no NaN or infinity).
    """
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (str, bool)) or obj is None:
        return obj
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, pathlib.PurePath):
        return str(obj)
    if hasattr(obj, "__array__") and not isinstance(obj, (list, tuple)):
        arr = np.asarray(obj)
        return to_jsonable(arr.item() if arr.ndim == 0 else arr.tolist())
    if isinstance(obj, (list, tuple, set, frozenset)):
        return [to_jsonable(v) for v in obj]
    return str(obj)


def write_json(path, obj: Any) -> pathlib.Path:
    """Write `obj` as indented JSON to `path` atomically (see [`hypoidjax.io.to_jsonable`][])."""
    return write_text(path, json.dumps(to_jsonable(obj), indent=2) + "\n")


def _cell(v: Any) -> Any:
    if isinstance(v, (bool, np.bool_)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return f"{float(v):.10g}"
    if hasattr(v, "__array__") and np.ndim(v) == 0:
        return _cell(np.asarray(v).item())
    return v


def write_csv(path, rows: Iterable[Mapping[str, Any]], columns: Sequence[str] | None = None) -> pathlib.Path:
    """Write `rows` (one mapping per row) as CSV to `path` atomically.

    **Arguments:**

    - `rows`: mappings from column name to value; floats are written with 10 significant
      digits, booleans as 0/1.
    - `columns`: the header, in order; default the keys of the first row. A row missing a
      column leaves it empty; a key not in `columns` is an error.
    """
    rows = list(rows)
    if columns is None:
        columns = list(rows[0]) if rows else []
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(columns), restval="")
    w.writeheader()
    for r in rows:
        w.writerow({k: _cell(v) for k, v in r.items()})
    return write_text(path, buf.getvalue())


def read_csv(path) -> list[dict[str, str]]:
    """The rows of a CSV file written by [`hypoidjax.io.write_csv`][], as dicts of strings."""
    p = pathlib.Path(path)
    try:
        with open(p, newline="", encoding="utf-8") as f:
            return list(csv.DictReader(f))
    except OSError as e:
        raise OutputError(f"cannot read '{p}': {_describe(e)}") from None
