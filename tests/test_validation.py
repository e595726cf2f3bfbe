"""Bad input across the public API: each raises ``ValueError`` naming the field and the value.

One row per bad input. Each row calls the API the way a user would get it wrong (a typo, a
state of the wrong length, NaN from an upstream computation, a corrupt file) and says what the
message must contain. None of them may surface as a CasADi ``RuntimeError``, a numpy
``TypeError`` or an ``AttributeError`` deep inside a solve.
"""

from __future__ import annotations

import math
import traceback
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import quadlab
from quadlab import scenarios
from quadlab.dynamics import hover_state, make_dynamics
from quadlab.integrators import make_rk4
from quadlab.nmpc import NMPC, WarmStart
from quadlab.obstacles import Box, Cylinder, min_clearance
from quadlab.params import MPCConfig, QuadParams
from quadlab.scenarios import Scenario
from quadlab.simulate import Plant, Push, SimResult, Wind, closed_loop

NAN, INF = math.nan, math.inf
PACKAGE = Path(quadlab.__file__).resolve().parent
HOVER = hover_state(0.0, 0.0, 1.0)
GOAL = hover_state(2.0, 0.0, 1.0)
PILLAR = Cylinder(3.0, 3.0, 0.3, 0.0, 2.0)
EMPTY = Scenario("empty", (), HOVER, GOAL, 2.0)


def with_(state, index: int, value: float) -> np.ndarray:
    out = np.array(state, dtype=float)
    out[index] = value
    return out


@pytest.fixture(scope="module")
def ctx(tmp_path_factory):
    """A default NMPC and a few files: a real result, and broken variants of it."""
    folder = tmp_path_factory.mktemp("results")
    nmpc = NMPC()
    good = closed_loop(nmpc, EMPTY, t_end=0.2)
    real = good.save(folder / "real.npz")
    raw = real.read_bytes()
    (folder / "truncated.npz").write_bytes(raw[: len(raw) // 2])
    (folder / "noise.npz").write_bytes(b"\x00\x01 this is not an archive " * 40)
    np.savez(folder / "other.npz", a=np.zeros(3))
    np.save(folder / "single.npy", np.zeros(3))
    fields = {name: getattr(good, name) for name in good.__dataclass_fields__}
    fields = {name: value for name, value in fields.items() if value is not None}
    np.savez(folder / "bad_shape.npz", **{**fields, "states": np.zeros((5, 11))})
    return SimpleNamespace(nmpc=nmpc, folder=folder, good=good)


# (id, call, message pattern). Each call takes the ctx fixture.
CASES = [
    # -- NMPC.solve: the measured state and the target ---------------------------------------
    (
        "solve-s0-short",
        lambda c: c.nmpc.solve(np.zeros(11), GOAL),
        r"s0 must have shape \(12,\), got \(11,\)",
    ),
    (
        "solve-s0-matrix",
        lambda c: c.nmpc.solve(np.zeros((12, 1)), GOAL),
        r"s0 must have shape \(12,\), got \(12, 1\)",
    ),
    (
        "solve-s0-nan",
        lambda c: c.nmpc.solve(with_(HOVER, 2, NAN), GOAL),
        r"s0 must be finite, got \[.*nan",
    ),
    (
        "solve-s0-inf",
        lambda c: c.nmpc.solve(with_(HOVER, 7, INF), GOAL),
        r"s0 must be finite, got \[.*inf",
    ),
    (
        "solve-s0-text",
        lambda c: c.nmpc.solve("hover", GOAL),
        r"s0 must be a sequence of numbers, got 'hover'",
    ),
    (
        "solve-sref-short",
        lambda c: c.nmpc.solve(HOVER, (2.0, 0.0, 1.0)),
        r"s_ref must have shape \(12,\), got \(3,\)",
    ),
    (
        "solve-sref-nan",
        lambda c: c.nmpc.solve(HOVER, with_(GOAL, 0, NAN)),
        r"s_ref must be finite, got \[nan",
    ),
    (
        "solve-warm-start-wrong-size",
        lambda c: c.nmpc.solve(HOVER, GOAL, WarmStart(np.zeros(5))),
        r"warm_start\.W must have shape \(\d+,\), got \(5,\): \[0\.0, 0\.0, 0\.0, 0\.0, 0\.0\]",
    ),
    (
        "solve-warm-start-nan",
        lambda c: c.nmpc.solve(HOVER, GOAL, WarmStart(np.full(c.nmpc.nlp.n_w, NAN))),
        r"warm_start\.W must be finite, got nan at index 0 of \d+",
    ),
    (
        "solve-warm-start-not-warm-start",
        lambda c: c.nmpc.solve(HOVER, GOAL, c.good),
        r"warm_start must be a WarmStart or None, got SimResult",
    ),
    # -- NMPC(): solver, modes, bounds -----------------------------------------------------
    ("nmpc-unknown-solver", lambda c: NMPC(solver="ipopt3"), r"unknown solver 'ipopt3'"),
    (
        "nmpc-bad-warm-mode",
        lambda c: NMPC(warm_start="shifted"),
        r"warm_start must be .*, got 'shifted'",
    ),
    (
        "nmpc-bad-cold-guess",
        lambda c: NMPC(cold_guess="random"),
        r"cold_guess must be .*, got 'random'",
    ),
    (
        "nmpc-bad-transcription",
        lambda c: NMPC(transcription="collocation"),
        r"transcription must be .*, got 'collocation'",
    ),
    (
        "nmpc-bad-solver-option",
        lambda c: NMPC(solver_options={"ipopt.max_itr": 5}),
        r"solver 'ipopt' rejected its options",
    ),
    (
        "nmpc-config-not-config",
        lambda c: NMPC(config={"N": 10}),
        r"config must be an? MPCConfig, got dict: \{'N': 10\}",
    ),
    (
        "nmpc-obstacle-not-obstacle",
        lambda c: NMPC(obstacles=[(3.0, 3.0, 0.3)]),
        r"obstacles\[0\] must be a Cylinder or Box, got tuple: \(3\.0, 3\.0, 0\.3\)",
    ),
    (
        "nmpc-thrust-beyond-vehicle",
        lambda c: NMPC(QuadParams(thrust_max=10.0), MPCConfig(thrust_max=15.0)),
        r"MPCConfig thrust bounds \[0.0, 15.0\] exceed the vehicle's \[0.0, 10.0\]",
    ),
    (
        "retune-structure",
        lambda c: NMPC().retune(N=10),
        r"changing \['N'\] alters the NLP's structure",
    ),
    ("retune-unknown-field", lambda c: c.nmpc.retune(Q=(1.0,) * 12), r"MPCConfig has no field 'Q'"),
    ("retune-zero-r", lambda c: c.nmpc.retune(r_diag=(0.0,) * 4), r"MPCConfig\.r_diag must be > 0"),
    # -- MPCConfig ------------------------------------------------------------------------------
    ("config-N-zero", lambda c: MPCConfig(N=0), r"MPCConfig\.N must be >= 1, got 0"),
    ("config-N-float", lambda c: MPCConfig(N=2.5), r"MPCConfig\.N must be an integer, got 2\.5"),
    ("config-dt-negative", lambda c: MPCConfig(dt=-0.1), r"MPCConfig\.dt must be > 0, got -0\.1"),
    (
        "config-dt-not-multiple",
        lambda c: MPCConfig(dt=0.1, dt_plant=0.03),
        r"MPCConfig\.dt = 0\.1 must be a whole multiple of MPCConfig\.dt_plant = 0\.03",
    ),
    (
        "config-r-zero",
        lambda c: MPCConfig(r_diag=(3.0, 0.0, 3.0, 3.0)),
        r"MPCConfig\.r_diag must be > 0, got \(3\.0, 0\.0",
    ),
    (
        "config-r-negative",
        lambda c: MPCConfig(r_diag=(-1.0,) * 4),
        r"MPCConfig\.r_diag must be >= 0, got -1\.0",
    ),
    (
        "config-q-negative",
        lambda c: MPCConfig(q_diag=(20.0,) * 11 + (-5.0,)),
        r"MPCConfig\.q_diag must be >= 0, got -5\.0",
    ),
    (
        "config-qf-nan",
        lambda c: MPCConfig(qf_diag=(NAN,) * 12),
        r"MPCConfig\.qf_diag must be finite",
    ),
    (
        "config-qf-length",
        lambda c: MPCConfig(qf_diag=(1.0,) * 11),
        r"MPCConfig\.qf_diag must have shape \(12,\), got \(11,\)",
    ),
    (
        "config-state-bounds-inverted",
        lambda c: MPCConfig(
            state_lower=with_(MPCConfig().state_lower, 2, 6.0),
            state_upper=with_(MPCConfig().state_upper, 2, 0.0),
        ),
        r"MPCConfig\.state_lower\[2\] = 6\.0 must be < state_upper\[2\] = 0\.0",
    ),
    (
        "config-thrust-inverted",
        lambda c: MPCConfig(thrust_min=15.0, thrust_max=0.0),
        r"MPCConfig needs thrust_min < thrust_max, got 15\.0 >= 0\.0",
    ),
    (
        "config-negative-buffer",
        lambda c: MPCConfig(buffer_xy=-0.01),
        r"MPCConfig\.buffer_xy must be >= 0, got -0\.01",
    ),
    (
        "config-soft-not-bool",
        lambda c: MPCConfig(soft="yes"),
        r"MPCConfig\.soft must be a bool, got 'yes'",
    ),
    (
        "config-unknown-cost",
        lambda c: MPCConfig(control_cost="hover"),
        r"MPCConfig\.control_cost must be .*, got 'hover'",
    ),
    (
        "config-with-unknown",
        lambda c: MPCConfig().with_(horizon=10),
        r"MPCConfig has no field 'horizon'",
    ),
    # -- QuadParams -----------------------------------------------------------------------------
    ("params-mass-zero", lambda c: QuadParams(m=0.0), r"QuadParams\.m must be > 0, got 0\.0"),
    ("params-inertia-nan", lambda c: QuadParams(Ix=NAN), r"QuadParams\.Ix must be finite, got nan"),
    (
        "params-thrust-inverted",
        lambda c: QuadParams(thrust_min=5.0, thrust_max=2.0),
        r"QuadParams needs thrust_min < thrust_max, got 5\.0 >= 2\.0",
    ),
    (
        "params-thrust-negative",
        lambda c: QuadParams(thrust_min=-1.0),
        r"QuadParams\.thrust_min must be >= 0, got -1\.0",
    ),
    (
        "params-scaled-zero",
        lambda c: QuadParams().scaled(mass=0.0),
        r"QuadParams\.scaled: mass .* got 0\.0",
    ),
    (
        "params-scaled-text",
        lambda c: QuadParams().scaled(inertia="1.2"),
        r"QuadParams\.scaled: inertia .* got '1\.2'",
    ),
    # -- obstacles --------------------------------------------------------------------------------
    (
        "cylinder-zero-radius",
        lambda c: Cylinder(1.0, 1.0, 0.0),
        r"Cylinder\.r must be > 0, got 0\.0",
    ),
    (
        "cylinder-zero-height",
        lambda c: Cylinder(1.0, 1.0, 0.3, 1.0, 1.0),
        r"Cylinder needs z_min < z_max, got 1\.0 >= 1\.0",
    ),
    (
        "cylinder-nan-centre",
        lambda c: Cylinder(NAN, 1.0, 0.3),
        r"Cylinder\.cx must be finite, got nan",
    ),
    (
        "box-zero-width",
        lambda c: Box(2.0, 2.0, 0.0, 1.0, 0.0, 1.0),
        r"Box needs x_min < x_max, got 2\.0 >= 2\.0",
    ),
    (
        "box-inverted-height",
        lambda c: Box(0.0, 1.0, 0.0, 1.0, 3.0, 1.0),
        r"Box needs z_min < z_max, got 3\.0 >= 1\.0",
    ),
    (
        "clearance-points-shape",
        lambda c: min_clearance(np.zeros((4, 2)), (PILLAR,)),
        r"points must have shape \(K, 3\), got \(4, 2\)",
    ),
    # -- scenarios ------------------------------------------------------------------------------
    (
        "scenario-unknown",
        lambda c: scenarios.get("three-pilars"),
        r"unknown scenario 'three-pilars'; valid names are: three-pillars",
    ),
    (
        "scenario-start-short",
        lambda c: Scenario("s", (), np.zeros(3), GOAL, 5.0),
        r"Scenario\.start must have shape \(12,\), got \(3,\)",
    ),
    (
        "scenario-target-nan",
        lambda c: Scenario("s", (), HOVER, with_(GOAL, 1, NAN), 5.0),
        r"Scenario\.target must be finite, got \[.*nan",
    ),
    (
        "scenario-start-inf",
        lambda c: Scenario("s", (), with_(HOVER, 6, -INF), GOAL, 5.0),
        r"Scenario\.start must be finite, got \[.*-inf",
    ),
    (
        "scenario-start-in-obstacle",
        lambda c: Scenario("s", (PILLAR,), hover_state(3.0, 3.0, 1.0), GOAL, 5.0),
        r"Scenario 's': start \[3\.0, 3\.0, 1\.0\] lies inside .*Cylinder\(cx=3\.0",
    ),
    (
        "scenario-target-in-buffer",
        # 0.35 m from the axis: outside the 0.3 m pillar, inside its 0.08 m buffer.
        lambda c: Scenario("s", (PILLAR,), HOVER, hover_state(3.35, 3.0, 1.0), 5.0),
        r"Scenario 's': target \[3\.35, 3\.0, 1\.0\] lies inside \(or within the buffer of\)",
    ),
    (
        "scenario-t-end-zero",
        lambda c: Scenario("s", (), HOVER, GOAL, 0.0),
        r"Scenario\.t_end must be > 0, got 0\.0",
    ),
    (
        "scenario-t-end-text",
        lambda c: Scenario("s", (), HOVER, GOAL, "10"),
        r"Scenario\.t_end must be a real number, got '10'",
    ),
    (
        "scenario-buffer-negative",
        lambda c: Scenario("s", (PILLAR,), HOVER, GOAL, 5.0, buffer_xy=-0.1),
        r"Scenario\.buffer_xy must be >= 0, got -0\.1",
    ),
    (
        "scenario-obstacle-bare",
        lambda c: Scenario("s", PILLAR, HOVER, GOAL, 5.0),
        r"Scenario\.obstacles must be a tuple of Cylinder or Box",
    ),
    (
        "scenario-obstacle-tuple",
        lambda c: Scenario("s", ((3.0, 3.0, 0.3),), HOVER, GOAL, 5.0),
        r"Scenario\.obstacles must hold Cylinder or Box, got tuple",
    ),
    # -- closed_loop ----------------------------------------------------------------------------
    (
        "loop-dt-not-multiple",
        lambda c: closed_loop(c.nmpc, EMPTY, dt_plant=0.03),
        r"dt = 0\.1 must be a whole multiple of dt_plant = 0\.03",
    ),
    (
        "loop-dt-plant-zero",
        lambda c: closed_loop(c.nmpc, EMPTY, dt_plant=0.0),
        r"dt_plant must be > 0, got 0\.0",
    ),
    (
        "loop-t-end-negative",
        lambda c: closed_loop(c.nmpc, EMPTY, t_end=-1.0),
        r"t_end must be > 0, got -1\.0",
    ),
    (
        "loop-t-end-nan",
        lambda c: closed_loop(c.nmpc, EMPTY, t_end=NAN),
        r"t_end must be finite, got nan",
    ),
    (
        "loop-t-end-bool",
        lambda c: closed_loop(c.nmpc, EMPTY, t_end=True),
        r"t_end must be a real number, got True",
    ),
    (
        "loop-t-end-tiny",
        lambda c: closed_loop(c.nmpc, EMPTY, t_end=0.004),
        r"t_end = 0\.004 s is shorter than one plant step",
    ),
    (
        "loop-unknown-scenario",
        lambda c: closed_loop(c.nmpc, "forrest"),
        r"unknown scenario 'forrest'",
    ),
    (
        "loop-plant-not-plant",
        lambda c: closed_loop(c.nmpc, EMPTY, plant="windy"),
        r"plant must be a Plant, got str",
    ),
    (
        "loop-controller-not-controller",
        lambda c: closed_loop(object(), EMPTY),
        r"controller must be an NMPC or provide \['solve'",
    ),
    (
        "loop-give-up-zero",
        lambda c: closed_loop(c.nmpc, EMPTY, give_up_after=0),
        r"give_up_after must be >= 1, got 0",
    ),
    # -- Wind, Push, Plant ----------------------------------------------------------------------
    (
        "wind-gust-negative",
        lambda c: Wind(gust_std=-0.1),
        r"Wind\.gust_std must be >= 0, got -0\.1",
    ),
    (
        "wind-period-zero",
        lambda c: Wind(gust_period=0.0),
        r"Wind\.gust_period must be > 0, got 0\.0",
    ),
    (
        "wind-mean-short",
        lambda c: Wind(mean=(1.0, 2.0)),
        r"Wind\.mean must have shape \(3,\), got \(2,\): \[1\.0, 2\.0\]",
    ),
    (
        "wind-mean-nan",
        lambda c: Wind(mean=(0.0, NAN, 0.0)),
        r"Wind\.mean must be finite, got \[0\.0, nan, 0\.0\]",
    ),
    (
        "wind-mean-text",
        lambda c: Wind(mean="east"),
        r"Wind\.mean must be a sequence of numbers, got 'east'",
    ),
    (
        "wind-std-text",
        lambda c: Wind(gust_std="0.1"),
        r"Wind\.gust_std must be a real number, got '0\.1'",
    ),
    ("wind-seed-negative", lambda c: Wind(seed=-1), r"Wind\.seed must be an integer >= 0, got -1"),
    ("wind-seed-float", lambda c: Wind(seed=1.5), r"Wind\.seed must be an integer >= 0, got 1\.5"),
    (
        "push-duration-zero",
        lambda c: Push((1.0, 0.0, 0.0), 1.0, 0.0),
        r"Push\.duration must be > 0, got 0\.0",
    ),
    (
        "push-start-negative",
        lambda c: Push((1.0, 0.0, 0.0), -1.0, 0.5),
        r"Push\.t_start must be >= 0, got -1\.0",
    ),
    (
        "push-force-short",
        lambda c: Push((1.0, 0.0)),
        r"Push\.force must have shape \(3,\), got \(2,\): \[1\.0, 0\.0\]",
    ),
    (
        "plant-noise-negative",
        lambda c: Plant(noise_std=-0.01),
        r"Plant\.noise_std must be >= 0, got -0\.01",
    ),
    (
        "plant-noise-length",
        lambda c: Plant(noise_std=(0.01,) * 11),
        r"Plant\.noise_std must have shape \(12,\), got \(11,\): \[0\.01",
    ),
    (
        "plant-noise-seed",
        lambda c: Plant(noise_seed=2.5),
        r"Plant\.noise_seed must be an integer >= 0, got 2\.5",
    ),
    (
        "plant-params",
        lambda c: Plant(params=MPCConfig()),
        r"Plant\.params must be a QuadParams, got MPCConfig",
    ),
    (
        "plant-euler-rates",
        lambda c: Plant(euler_rates="small"),
        r"Plant\.euler_rates must be .*, got 'small'",
    ),
    (
        "plant-wind-not-wind",
        lambda c: Plant(wind=(0.1, 0.0, 0.0)),
        r"Plant\.wind must be a Wind, got tuple: \(0\.1, 0\.0, 0\.0\)",
    ),
    (
        "plant-push-not-push",
        lambda c: Plant(push=1.0),
        r"Plant\.push must be a Push, got float: 1\.0",
    ),
    # -- SimResult.load -------------------------------------------------------------------------
    (
        "load-missing",
        lambda c: SimResult.load(c.folder / "missing.npz"),
        r"SimResult\.load: no such file '.*missing\.npz'",
    ),
    (
        "load-folder",
        lambda c: SimResult.load(c.folder),
        r"SimResult\.load: no such file '.*results",
    ),
    (
        "load-noise",
        lambda c: SimResult.load(c.folder / "noise.npz"),
        r"SimResult\.load: '.*noise\.npz' is not a valid result file",
    ),
    (
        "load-truncated",
        lambda c: SimResult.load(c.folder / "truncated.npz"),
        r"SimResult\.load: '.*truncated\.npz' is not a valid result file",
    ),
    (
        "load-single-array",
        lambda c: SimResult.load(c.folder / "single.npy"),
        r"SimResult\.load: '.*single\.npy' is not a valid result file: it holds a single array",
    ),
    (
        "load-other-archive",
        lambda c: SimResult.load(c.folder / "other.npz"),
        r"SimResult\.load: '.*other\.npz' is not a valid result file: it lacks the fields \['t'",
    ),
    (
        "load-bad-shape",
        lambda c: SimResult.load(c.folder / "bad_shape.npz"),
        r"SimResult\.load: '.*bad_shape\.npz' has states of shape \(5, 11\)",
    ),
    # -- integrators ----------------------------------------------------------------------------
    (
        "rk4-dt-zero",
        lambda c: make_rk4(make_dynamics(QuadParams()), 0.0),
        r"dt must be > 0, got 0\.0",
    ),
]


@pytest.mark.parametrize(("call", "pattern"), [pytest.param(c, p, id=i) for i, c, p in CASES])
def test_bad_input_raises_a_value_error_that_names_it(ctx, call, pattern):
    with pytest.raises(ValueError, match=pattern) as info:
        call(ctx)
    # A message a user can act on, not a solver backtrace (the solver-option row quotes CasADi's
    # own "unknown option" line, which is the useful part).
    if "rejected its options" not in str(info.value):
        assert "casadi" not in str(info.value).lower()
    # Raised by quadlab's own check, not by numpy or CasADi tripping over the value further in.
    origin = Path(traceback.extract_tb(info.tb)[-1].filename).resolve()
    assert PACKAGE in origin.parents, f"raised in {origin}"


def test_the_good_file_still_loads(ctx):
    back = SimResult.load(ctx.folder / "real.npz")
    assert np.array_equal(back.states, ctx.good.states)


def test_nmpc_refuses_a_bare_obstacle():
    with pytest.raises(ValueError, match=r"obstacles must be an iterable"):
        NMPC(obstacles=PILLAR)
