"""Tests of quadlab.codegen, the compiled RTI and the compiled NMPC: the compiled functions are
the interpreted ones, the disk cache is reused for one structure and rebuilt for another, and
without a compiler everything runs interpreted.

Small horizons keep each compile to a second or two.
"""

from __future__ import annotations

import logging

import casadi as ca
import numpy as np
import pytest

from quadlab import codegen
from quadlab.dynamics import hover_state, hover_thrust
from quadlab.nmpc import NMPC
from quadlab.obstacles import Cylinder
from quadlab.ocp import build_nlp
from quadlab.params import MPCConfig, QuadParams
from quadlab.rti import RTIController, rti_functions

PARAMS = QuadParams()
SMALL = MPCConfig(N=4, soft_states=False)
ONE = (Cylinder(1.0, 1.0, 0.3),)
TWO = (Cylinder(1.0, 1.0, 0.3), Cylinder(-1.0, 0.5, 0.2))
START, TARGET = hover_state(0.0, 0.0, 1.0), hover_state(1.0, 0.5, 1.5)

needs_gcc = pytest.mark.skipif(codegen.find_compiler() is None, reason="no C compiler")


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """An empty cache directory of its own for each test."""
    monkeypatch.setenv("QUADLAB_CACHE", str(tmp_path))
    return tmp_path


def small_functions(obstacles=ONE) -> list[ca.Function]:
    return list(rti_functions(build_nlp(PARAMS, SMALL, obstacles, layout="stagewise")))


@needs_gcc
def test_compiled_functions_match_the_interpreted_ones_on_random_points(cache):
    nlp = build_nlp(PARAMS, SMALL, ONE, layout="stagewise")
    interpreted = rti_functions(nlp)
    library = codegen.compile_functions("test", interpreted)
    assert library is not None and library.compiled and library.path.parent == cache
    rng = np.random.default_rng(3)
    for _ in range(5):
        w = rng.standard_normal(nlp.n_w) + np.concatenate(
            [np.full(4, hover_thrust(PARAMS)), np.zeros(nlp.n_w - 4)]
        )
        p = nlp.playout.pack(
            s0=rng.standard_normal(12), s_ref=rng.standard_normal(12),
            q=rng.uniform(0.5, 20.0, 12), r=rng.uniform(0.5, 20.0, 4),
            qf=rng.uniform(0.5, 20.0, 12), a_ref=rng.uniform(1.0, 3.0, 4), rho=100.0,
        )
        for f in interpreted:
            expected, got = f(w, p), library[f.name()](w, p)
            expected = expected if isinstance(expected, tuple) else (expected,)
            got = got if isinstance(got, tuple) else (got,)
            for e, g in zip(expected, got, strict=True):
                assert e.sparsity() == g.sparsity()
                e, g = np.asarray(ca.DM(e).full()), np.asarray(ca.DM(g).full())
                np.testing.assert_allclose(g, e, rtol=1e-12, atol=1e-12 * max(1, abs(e).max()))


@needs_gcc
def test_the_cache_is_reused_for_one_structure_and_rebuilt_for_another(cache):
    first = codegen.compile_functions("test", small_functions())
    count, mtime = codegen.compile_count(), first.path.stat().st_mtime_ns
    again = codegen.compile_functions("test", small_functions())
    assert not again.compiled and again.path == first.path
    assert codegen.compile_count() == count and first.path.stat().st_mtime_ns == mtime
    assert again.seconds < 1.0
    other = codegen.compile_functions("test", small_functions(TWO))
    assert other.compiled and other.path != first.path
    assert codegen.compile_count() == count + 1
    assert sorted(p.name for p in cache.glob("*.so")) == sorted([first.path.name, other.path.name])


@needs_gcc
def test_the_compiled_rti_takes_the_interpreted_step(cache):
    compiled = RTIController(PARAMS, SMALL, ONE, compiled=True)
    interpreted = RTIController(PARAMS, SMALL, ONE)
    assert compiled.compiled and not interpreted.compiled
    a, b = compiled.solve(START, TARGET), interpreted.solve(START, TARGET)
    assert a.success and b.success
    np.testing.assert_allclose(a.W, b.W, atol=1e-9)
    assert a.cost == pytest.approx(b.cost, rel=1e-12)
    # A second controller of the same structure loads the library instead of compiling.
    count = codegen.compile_count()
    assert RTIController(PARAMS, SMALL, ONE, compiled=True).compiled
    assert codegen.compile_count() == count


def test_without_a_compiler_it_runs_interpreted_and_says_so_once(cache, monkeypatch, caplog):
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setattr(codegen.shutil, "which", lambda name: None)
    monkeypatch.setattr(codegen, "_SAID", set())
    assert codegen.find_compiler() is None
    count = codegen.compile_count()
    with caplog.at_level(logging.WARNING, logger="quadlab.codegen"):
        assert codegen.compile_functions("test", small_functions()) is None
        rti = RTIController(PARAMS, SMALL, ONE, compiled=True)
        RTIController(PARAMS, SMALL, TWO, compiled=True)
    assert not rti.compiled and codegen.compile_count() == count
    assert list(cache.glob("*.so")) == []
    said = [r for r in caplog.records if "no C compiler" in r.getMessage()]
    assert len(said) == 1
    sol = rti.solve(START, TARGET)
    assert sol.success, sol.status


def test_the_cache_directory_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("QUADLAB_CACHE", str(tmp_path / "x"))
    assert codegen.cache_dir() == tmp_path / "x"
    monkeypatch.delenv("QUADLAB_CACHE")
    assert codegen.cache_dir() == codegen.Path.home() / ".cache" / "quadlab"


def test_rti_rejects_a_non_boolean_compiled():
    with pytest.raises(ValueError, match="compiled"):
        RTIController(PARAMS, SMALL, compiled="yes")


# -- the compiled NLP of the converged NMPC ----------------------------------------------------


@needs_gcc
def test_the_compiled_nmpc_solves_the_interpreted_nlp_and_is_cached(cache):
    compiled = NMPC(PARAMS, SMALL, ONE, compiled=True)
    interpreted = NMPC(PARAMS, SMALL, ONE)
    assert compiled.compiled and not interpreted.compiled
    assert compiled.library.path.parent == cache
    a, b = compiled.solve(START, TARGET), interpreted.solve(START, TARGET)
    assert a.success and b.success, (a.status, b.status)
    # The same functions to rounding: IPOPT takes the same path to the same optimum.
    assert a.iterations == b.iterations
    np.testing.assert_allclose(a.W, b.W, atol=1e-9)
    # Same structure: loaded, not compiled; another structure: its own library.
    count = codegen.compile_count()
    again = NMPC(PARAMS, SMALL, ONE, compiled=True)
    assert again.compiled and codegen.compile_count() == count
    assert again.library.path == compiled.library.path and again.build_time < 1.0
    other = NMPC(PARAMS, SMALL, TWO, compiled=True)
    assert other.compiled and other.library.path != compiled.library.path
    assert codegen.compile_count() == count + 1


@needs_gcc
def test_the_compiled_fatrop_solves_the_interpreted_nlp(cache):
    # fatrop finds its stages in the same compiled functions (the structure detection reads
    # their sparsity, which the library keeps).
    compiled = NMPC(PARAMS, SMALL, ONE, solver="fatrop", compiled=True)
    interpreted = NMPC(PARAMS, SMALL, ONE, solver="fatrop")
    assert compiled.compiled and compiled.nlp.layout.name == "stagewise"
    a, b = compiled.solve(START, TARGET), interpreted.solve(START, TARGET)
    assert a.success and b.success, (a.status, b.status)
    assert a.iterations == b.iterations
    np.testing.assert_allclose(a.W, b.W, atol=1e-8)


def test_the_nmpc_without_a_compiler_runs_interpreted(cache, monkeypatch, caplog):
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setattr(codegen.shutil, "which", lambda name: None)
    monkeypatch.setattr(codegen, "_SAID", set())
    with caplog.at_level(logging.WARNING, logger="quadlab.codegen"):
        nmpc = NMPC(PARAMS, SMALL, ONE, compiled=True)
    assert not nmpc.compiled and list(cache.glob("*.so")) == []
    assert any("no C compiler" in r.getMessage() for r in caplog.records)
    assert nmpc.solve(START, TARGET).success


def test_nmpc_rejects_a_non_boolean_compiled():
    with pytest.raises(ValueError, match="compiled"):
        NMPC(PARAMS, SMALL, compiled=1)


def _square() -> ca.Function:
    x = ca.SX.sym("x")
    return ca.Function("square_for_cache_test", [x], [x**2])


@pytest.fixture(autouse=True)
def _fresh_process_state(monkeypatch):
    # Each test as a fresh process: no private folder yet, no warning said yet.
    monkeypatch.setattr(codegen, "_PRIVATE", [])
    monkeypatch.setattr(codegen, "_SAID", set())


def test_the_cache_folder_is_created_for_the_user_alone(cache):
    folder = cache / "fresh"
    import os

    os.environ["QUADLAB_CACHE"] = str(folder)
    library = codegen.compile_functions("t", [_square()])
    if library is None:
        pytest.skip("no C compiler")
    assert library.path.parent == folder
    assert folder.stat().st_mode & 0o077 == 0
    assert library.path.stat().st_mode & 0o022 == 0


def test_a_cache_folder_others_can_write_to_is_refused(cache, caplog):
    cache.chmod(0o777)
    with caplog.at_level(logging.WARNING, logger="quadlab.codegen"):
        library = codegen.compile_functions("t", [_square()])
    if library is None:
        pytest.skip("no C compiler")
    assert library.path.parent != cache
    assert not list(cache.glob("*.so"))
    assert "can be written by other users" in caplog.text
    assert float(library["square_for_cache_test"](3.0)) == 9.0


def test_a_cached_library_others_can_write_to_is_refused_and_compiled_afresh(cache, caplog):
    first = codegen.compile_functions("t", [_square()])
    if first is None:
        pytest.skip("no C compiler")
    first.path.chmod(0o666)
    with caplog.at_level(logging.WARNING, logger="quadlab.codegen"):
        second = codegen.compile_functions("t", [_square()])
    assert second.path != first.path and second.compiled
    assert "refusing the cached library" in caplog.text


def test_a_cached_library_of_another_user_is_refused(cache, caplog, monkeypatch):
    first = codegen.compile_functions("t", [_square()])
    if first is None:
        pytest.skip("no C compiler")
    import os

    real = os.getuid()
    # The cache folder stays ours; the library looks as if another user had put it there.
    monkeypatch.setattr(codegen, "_untrusted", lambda path: (
        None if path.is_dir() else f"{path} belongs to another user (uid {real + 1})"))
    with caplog.at_level(logging.WARNING, logger="quadlab.codegen"):
        second = codegen.compile_functions("t", [_square()])
    assert second.path != first.path
    assert "belongs to another user" in caplog.text
