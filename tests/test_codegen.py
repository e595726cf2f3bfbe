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
from quadlab.nmpc import NMPC, build_nlp
from quadlab.obstacles import Cylinder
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
