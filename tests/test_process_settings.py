"""What `import hypoidjax` sets for the process (docs/cli.md, 'Process settings')."""

import os
import subprocess
import sys

import pytest

from hypoidjax import _known_jaxlib


_PROBE = "import os, hypoidjax, jax.numpy as jnp; float(jnp.ones(3).sum()); print(os.environ.get('XLA_FLAGS', ''))"


def _flags_seen(**env) -> str:
    """XLA_FLAGS after `import hypoidjax` in a fresh process that then computes (so XLA parsed them)."""
    base = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "HYPOIDJAX_XLA_FUSION_EMITTERS")}
    out = subprocess.run(
        [sys.executable, "-c", _PROBE],
        env={**base, "JAX_PLATFORMS": "cpu", **env},
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout.strip().splitlines()[-1] if out.stdout.strip() else ""


@pytest.mark.skipif(not _known_jaxlib("0.10"), reason="the emitter flag is set only on jaxlib 0.10")
def test_the_emitter_flag_is_set_accepted_and_can_be_left_out():
    assert "--xla_cpu_use_fusion_emitters=false" in _flags_seen()
    assert "fusion_emitters" not in _flags_seen(HYPOIDJAX_XLA_FUSION_EMITTERS="1")
    own = "--xla_cpu_use_fusion_emitters=true"
    assert _flags_seen(XLA_FLAGS=own).count("fusion_emitters") == 1


def test_known_jaxlib_compares_major_and_minor():
    import importlib.metadata

    release = ".".join(importlib.metadata.version("jaxlib").split(".")[:2])
    assert _known_jaxlib(release) and not _known_jaxlib("0.0")


def test_import_and_the_command_line_leave_diffrax_optimistix_and_scipy_unloaded_until_used():
    code = (
        "import sys, hypoidjax, hypoidjax.cli\n"
        "seen = lambda: [m in sys.modules for m in ('diffrax', 'optimistix', 'lineax', 'scipy.linalg')]\n"
        "print(*seen()); hypoidjax.steady_state; print(*seen())"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    first, second = (line.split() for line in out.stdout.strip().splitlines()[-2:])
    assert first == ["False"] * 4 and second[0] == "True"


def test_lazy_names_agree_with_their_declaration_and_resolve():
    import ast
    import importlib
    import pathlib

    import hypoidjax

    tree = ast.parse(pathlib.Path(hypoidjax.__file__).read_text())
    guarded = next(n for n in tree.body if isinstance(n, ast.If) and getattr(n.test, "id", "") == "TYPE_CHECKING")
    declared = {(node.module, a.name) for node in guarded.body for a in node.names}
    lazy = {(module, name) for module, names in hypoidjax._LAZY.items() for name in names}
    assert declared == lazy
    for module, name in sorted(lazy):
        assert getattr(hypoidjax, name) is getattr(importlib.import_module(f"hypoidjax.{module}"), name)
        assert name in dir(hypoidjax)
    with pytest.raises(AttributeError, match="no attribute 'not_a_name'"):
        hypoidjax.not_a_name  # noqa: B018
