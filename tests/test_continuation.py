"""Continuation: bounds, step control, discretisation hooks, ahead-of-time timing, the cache."""

import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import hypoidjax as hj


KW = dict(harmonics=1, samples=16, max_points=800)


@pytest.fixture(scope="module")
def duffing():
    return hj.Duffing()


@pytest.fixture(scope="module")
def up(duffing):
    return hj.continuation(duffing, 0.5, 2.0, max_step_omega=0.01, **KW)


def test_branch_ends_exactly_at_the_bounds(duffing, up):
    d = up.to_numpy()
    assert up.ok and d["omega"][0] == 0.5 and d["omega"][-1] == 2.0
    down = hj.continuation(duffing, 0.5, 2.0, direction=-1, max_step_omega=0.01, **KW)
    e = down.to_numpy()
    assert down.ok and e["omega"][0] == 2.0 and e["omega"][-1] == 0.5
    # Both directions find the same folds (located, so to far better than the grid spacing).
    assert np.allclose(sorted(up.turning_points()), sorted(down.turning_points()), atol=1e-8)
    # The last point solves the harmonic balance at the bound.
    assert float(jnp.max(jnp.abs(up.hb.residual(duffing, up.coeffs[len(up) - 1], 2.0)))) < 1e-8


def test_steps_are_bounded_in_omega_and_in_the_solution(up):
    d = up.to_numpy()
    assert np.max(np.abs(np.diff(d["omega"]))) <= 0.01 * (1 + 1e-9)
    c = d["coeffs"].reshape(len(d["omega"]), -1)
    change = np.linalg.norm(np.diff(c, axis=0), axis=1) / np.maximum(
        np.linalg.norm(c[:-1], axis=1), np.linalg.norm(c[1:], axis=1)
    )
    assert np.max(change) <= 3 * 0.05 + 1e-12


def test_a_smaller_max_step_omega_gives_more_points(duffing, up):
    coarse = hj.continuation(duffing, 0.5, 2.0, max_step_omega=0.05, **KW)
    assert len(coarse) < len(up)
    assert np.max(np.abs(np.diff(coarse.to_numpy()["omega"]))) <= 0.05 * (1 + 1e-9)


def test_segments_end_at_the_located_folds(up):
    segs = up.segments()
    assert [s.stable for s in segs] == [True, False, True]
    assert segs[1].kind == "fold"  # the saddle between the folds
    folds = sorted(float(p.omega) for p in up.bifurcations("fold"))
    assert sorted([segs[0].omega[-1], segs[1].omega[-1]]) == folds
    assert segs[0].stop is segs[1].start and segs[1].stop is segs[2].start
    assert up.stable_ranges()[0][0] == 0.5 and up.stable_ranges()[-1][1] == 2.0
    lo, hi = up.unstable_ranges("fold")[0]
    assert [lo, hi] == folds
    assert up.unstable_ranges("period-doubling") == []


def test_hb_object_and_keywords_give_the_same_branch(duffing, up):
    b = hj.continuation(duffing, 0.5, 2.0, hb=hj.HarmonicBalance(1, 16), max_step_omega=0.01, max_points=800)
    assert len(b) == len(up)
    assert np.array_equal(np.asarray(b.omega), np.asarray(up.omega))
    assert b.coeffs.shape == (800, 3, 1) and b.unknowns.shape == (800, 3)


def test_start_takes_full_coefficients_and_refuses_other_shapes(duffing):
    b = hj.continuation(duffing, 0.5, 0.6, start=np.zeros((3, 1)), formulation="full", **KW)
    assert b.ok
    with pytest.raises(ValueError, match="start"):
        hj.continuation(duffing, 0.5, 0.6, start=np.zeros((5, 1)), **KW)
    with pytest.raises(ValueError, match="formulation='bogus'"):
        hj.continuation(duffing, 0.5, 0.6, formulation="bogus", **KW)
    with pytest.raises(ValueError, match="max_step_omega"):
        hj.continuation(duffing, 0.5, 0.6, max_step_omega=0.0, **KW)


def test_timed_continuation_solves_once_and_matches(duffing, up):
    b, times = hj.timed_continuation(duffing, 0.5, 2.0, max_step_omega=0.01, **KW)
    assert set(times) == {"compile_s", "solve_s", "locate_s", "overlap_s"}
    assert all(v >= 0 for v in times.values()) and times["solve_s"] >= times["locate_s"]
    assert np.array_equal(np.asarray(b.omega), np.asarray(up.omega))
    assert [float(p.omega) for p in b.bifurcations()] == [float(p.omega) for p in up.bifurcations()]


_PROBE = """
import json, hypoidjax as hj
print(json.dumps(hj.enable_compilation_cache()))
"""


def _probe(env):
    out = subprocess.run(
        [sys.executable, "-c", _PROBE], env={**os.environ, **env}, capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_compilation_cache_is_written_then_reused_or_says_why_not(tmp_path):
    env = {"HYPOIDJAX_CACHE_DIR": str(tmp_path), "HYPOIDJAX_NO_CACHE": ""}
    first = _probe(env)
    assert first["enabled"] and first["path"] == str(tmp_path) and first["entries"] == 0
    second = _probe(env)
    assert second["entries"] > 0
    assert second["reused"] is True or "rejects" in second["message"]
    if second["reused"]:  # the verdict is kept: the next run does not probe, unless its key differs
        third = _probe(env)
        assert third["reused"] is True and "earlier run" in third["message"]
        (tmp_path / "probe.json").write_text(json.dumps({"key": "another jax", "reused": True}))
        fourth = _probe(env)
        assert fourth["reused"] is True and "earlier run" not in fourth["message"]
    off = _probe({**env, "HYPOIDJAX_NO_CACHE": "1"})
    assert off["enabled"] is False and "HYPOIDJAX_NO_CACHE" in off["message"]


_PROGRAM = """
import json, sys
import numpy as np
import hypoidjax as hj
hj.enable_compilation_cache()
if sys.argv[1] == "rotor":
    system = hj.preset("ch5-light-ti")
    lo, hi = float(system.hz_to_omega(300.0)), float(system.hz_to_omega(320.0))
    b, _ = hj.timed_continuation(system, lo, hi, harmonics=2, max_points=50)
else:
    system = hj.Duffing() if sys.argv[1] == "package" else type("Mine", (hj.Duffing,), {})()
    b, _ = hj.timed_continuation(system, 0.5, 2.0, harmonics=1, samples=16, max_points=200)
s = hj.cache_status()
print(json.dumps({"read": s["programs_read"], "written": s["programs_written"],
                  "values": [s["values_read"], s["values_written"]],
                  "rms": np.asarray(b.rms)[: len(b)].tolist(), "folds": [float(p.omega) for p in b.bifurcations()]}))
"""


def _program(env, which):
    out = subprocess.run(
        [sys.executable, "-c", _PROGRAM, which], env={**os.environ, **env}, capture_output=True, text=True, timeout=600
    )
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_stored_programs_skip_the_trace_and_give_the_same_branch(tmp_path):
    """A second process reads the compiled start guess, loop, multipliers and locator back and
    gets the same branch bit for bit; a user's class is never stored."""
    env = {"HYPOIDJAX_CACHE_DIR": str(tmp_path), "HYPOIDJAX_NO_CACHE": ""}
    first = _program(env, "package")
    assert (first["read"], first["written"]) == (0, 4)
    second = _program(env, "package")
    assert (second["read"], second["written"]) == (4, 0)
    assert second["rms"] == first["rms"] and second["folds"] == first["folds"] and len(first["folds"]) == 2
    mine = _program(env, "user")
    assert (mine["read"], mine["written"]) == (0, 0)
    assert np.allclose(mine["rms"], first["rms"], rtol=0, atol=1e-12)


@pytest.mark.slow
def test_stored_programs_of_an_assembly(tmp_path):
    """The geared rotor's loop, multipliers and locator are stored too: its forces build no module under the
    trace (a module's runtime validation is a host callback, and an executable holding one is
    not stored), and its eigenvalues and linear solves run in a process that never lowered them
    (the LAPACK kernels are loaded before a stored executable runs)."""
    env = {"HYPOIDJAX_CACHE_DIR": str(tmp_path), "HYPOIDJAX_NO_CACHE": ""}
    first = _program(env, "rotor")
    assert (first["read"], first["written"]) == (0, 4)
    assert first["values"] == [0, 1]  # the preset rotor (shaft condensations, bearing operating points)
    second = _program(env, "rotor")
    assert (second["read"], second["written"]) == (4, 0)
    assert second["values"] == [1, 0]
    assert second["rms"] == first["rms"]


def test_stored_value_reads_back_the_same_value_and_skips_what_it_cannot_key(tmp_path, monkeypatch):
    """`stored_value`: computed once, unpickled afterwards (equal leaves, equal tree); a traced
    argument, a lambda argument or the cache switched off bypass the store."""
    from hypoidjax import _cache

    monkeypatch.setitem(_cache._STATE, "enabled", True)
    monkeypatch.setitem(_cache._STATE, "path", str(tmp_path))
    monkeypatch.setattr(_cache, "_VALUES", {})
    calls = []

    def build(k, scale=1.0, **_):
        calls.append(k)
        return hj.FourierSeries(jnp.asarray([1.0, 0.1 * k, 0.0]) * scale)

    a = _cache.stored_value(build, (3,), "build", {"scale": 2.0})
    monkeypatch.setattr(_cache, "_VALUES", {})  # a new process: only the file remains
    b = _cache.stored_value(build, (3,), "build", {"scale": 2.0})
    c = _cache.stored_value(build, (4,), "build", {"scale": 2.0})
    assert calls == [3, 4] and len(list((tmp_path / "values").iterdir())) == 2
    assert jax.tree_util.tree_structure(a) == jax.tree_util.tree_structure(b)
    assert np.array_equal(np.asarray(a.coeffs), np.asarray(b.coeffs))
    assert not np.array_equal(np.asarray(b.coeffs), np.asarray(c.coeffs))
    jax.jit(lambda s: _cache.stored_value(build, (3,), "build", {"scale": s}).coeffs)(2.0)
    _cache.stored_value(build, (3,), "build", {"scale": 2.0, "tag": lambda: 0})  # a lambda: not keyed
    monkeypatch.setitem(_cache._STATE, "enabled", False)
    _cache.stored_value(build, (3,), "build", {"scale": 2.0})
    assert len(calls) == 5


def test_the_program_store_prunes_its_least_recently_used_entries(tmp_path, monkeypatch):
    """Past its limit the store removes the oldest entries (by use) down to 3/4 of it, never the
    one just written."""
    from hypoidjax import _cache

    names = [f"p{i}.xla" for i in range(6)]
    for i, name in enumerate(names):
        (tmp_path / name).write_bytes(b"x" * 1000)
        os.utime(tmp_path / name, (1000 + i, 1000 + i))
    os.utime(tmp_path / "p0.xla", (2000, 2000))  # read recently: kept
    monkeypatch.setenv("HYPOIDJAX_PROGRAMS_MAX_MB", str(4000 / (1 << 20)))
    _cache._prune(tmp_path, tmp_path / "p1.xla")  # 6000 bytes > 4000: down to 3000
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p0.xla", "p1.xla", "p5.xla"]
    monkeypatch.setenv("HYPOIDJAX_PROGRAMS_MAX_MB", "1")
    _cache._prune(tmp_path, tmp_path / "p1.xla")  # under the limit: nothing removed
    assert len(list(tmp_path.iterdir())) == 3


def _doubled_mean(s):
    return jnp.concatenate([s.coeffs, s.coeffs])


def test_eval_shape_memo_keys_on_the_layout_not_the_values(monkeypatch):
    """The memoised abstract evaluation runs once per layout (tree, array shapes, other leaves):
    other values of the same layout reuse it, another shape does not, and an unhashable static
    part is evaluated every time."""
    from hypoidjax import _cache

    monkeypatch.setattr(_cache, "_SHAPES", {})
    calls = []

    def counted(s):
        calls.append(1)
        return _doubled_mean(s)

    a = _cache.eval_shape_memo(counted, hj.FourierSeries(jnp.asarray([1.0, 0.1, 0.0])))
    b = _cache.eval_shape_memo(counted, hj.FourierSeries(jnp.asarray([5.0, 0.0, 0.2])))
    c = _cache.eval_shape_memo(counted, hj.FourierSeries(jnp.asarray([1.0, 0.1, 0.0, 0.3, 0.0])))
    assert (a.shape, b.shape, c.shape) == ((6,), (6,), (10,)) and len(calls) == 2
    with_static = lambda s, _: counted(s)  # noqa: E731
    for static in (3, 3, {3}, {3}):  # a set cannot be hashed: no key
        _cache.eval_shape_memo(with_static, hj.FourierSeries(jnp.ones(3)), static)
    assert len(calls) == 5


@pytest.mark.parametrize("n", [0, 1, 64, 65, 130])
def test_valid_rows_maps_the_branch_rows_only(n):
    """`_valid_rows` (the branch's coefficients and statistics, in chunks of 64 rows) equals
    the vmap on the first `n` rows and is zero past them, for counts on and off the chunk
    boundaries and a buffer (130) that is not a multiple of the chunk."""
    from hypoidjax._solvers.continuation import _valid_rows

    rows = jnp.asarray(np.random.default_rng(0).normal(size=(130, 3)))
    fn = lambda r: (jnp.sin(r) * r[0], jnp.sum(r))
    got = jax.jit(lambda r, k: _valid_rows(fn, r, k))(rows, n)
    want = jax.vmap(fn)(rows)
    for g, w in zip(got, want):
        np.testing.assert_array_equal(np.asarray(g[:n]), np.asarray(w[:n]))
        assert not np.any(np.asarray(g[n:]))
