"""No notebook gives an exercise's answer away before the exercise.

For every exercise cell (a code cell that calls ``check_...(`` or ``exercises.check_...(``) the
right numbers come from the check's own module: its private table ``_ANSWERS`` maps the check's
name to a function of the check's arguments other than the answer. Every number a reader sees in
a markdown cell or a committed output *before* the exercise cell is read as a whole token, in
whatever form a notebook prints it (``0.76``, ``1.0e+04``, ``10^4``, ``10,000``), and flagged
when a reader could hand it in as the answer. Build-it checks have no number to leak and no
entry in the tables; checks whose module has no table are not covered.
"""

from __future__ import annotations

import ast
import importlib
import inspect
import re
from dataclasses import dataclass
from pathlib import Path

import nbformat
import numpy as np
import pytest

import quadlab
from quadlab import exercises

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))
CHECK_CALL = re.compile(r"\bcheck_\w+\s*\(")
TEXT_OUTPUTS = ("text/plain", "text/markdown", "text/html", "text/latex")
_UNKNOWN = object()  # an argument that names a notebook variable: it cannot be evaluated here

# Notebooks that still show an answer before its exercise; the failure message lists where.
KNOWN_LEAKS: set[str] = set()


@dataclass(frozen=True)
class Leak:
    """An answer token shown in ``cell``, before the exercise in ``exercise_cell``."""

    notebook: str
    exercise_cell: int
    check: str
    token: str
    cell: int

    def __str__(self) -> str:
        return (f"{self.notebook}: cell {self.cell} shows {self.token!r}, the answer of "
                f"{self.check} in cell {self.exercise_cell}")


# ---------------------------------------------------------------------------------------------
# Numbers as a notebook prints them
# ---------------------------------------------------------------------------------------------

NUMBER = re.compile(
    r"(?<![\w.])(?:"
    r"10\^\{?(?P<power>[-+]?\d+)\}?|10\*\*(?P<power2>[-+]?\d+)"  # 10^4, 10^{4}, 10**4
    r"|(?P<plain>[-+]?(?:\d{1,3}(?:,\d{3})+|\d+)(?:\.\d+)?(?:[eE][-+]?\d+)?)"
    r")(?![\w]|\.\d)"  # nothing glued on: 11.23 and 1.234 are not 1.23
)


def numbers_in(text: str) -> list[tuple[str, float]]:
    """Every whole number token of ``text``, and its value."""
    out = []
    for m in NUMBER.finditer(text):
        power = m.group("power") or m.group("power2")
        value = 10.0 ** int(power) if power else float(m.group("plain").replace(",", ""))
        out.append((m.group(0), value))
    return out


def _significant_digits(token: str) -> int:
    if "^" in token or "**" in token:
        return 1
    mantissa = re.split("[eE]", token)[0].lstrip("-+").replace(",", "")
    return len(mantissa.replace(".", "").lstrip("0"))


def searched(answer: float) -> bool:
    """Whether an answer is worth looking for: zero and whole numbers below 100 (an order, a
    row, a count of steps) are in every other sentence, so a hit would not tell a leak from
    prose."""
    return answer != 0 and not (answer == round(answer) and abs(answer) < 100)


def gives_away(token: str, value: float, answer: float) -> bool:
    """Whether a reader could hand ``token`` in for ``answer`` (either sign): with three or more
    significant digits, within 0.5 % (every check accepts that much); with fewer, within 0.1 %.
    So 0.76 gives away 0.7600, 1.471 gives away 1.4715 and 1e4 gives away 10^4; but 1.6 does not
    give away 1.55, nor 0.27 0.2687: such short numbers turn up in prose by coincidence."""
    tolerance = 5e-3 if _significant_digits(token) >= 3 else 1e-3
    return abs(abs(value) - abs(answer)) <= tolerance * abs(answer)


# ---------------------------------------------------------------------------------------------
# Exercise cells and their answers
# ---------------------------------------------------------------------------------------------


def _namespace() -> dict:
    """What an exercise call's arguments may name: the exercises' exports, numpy, quadlab."""
    names = {name: getattr(exercises, name) for name in exercises.__all__}
    names |= {name: getattr(quadlab, name) for name in quadlab.__all__}
    return names | {"exercises": exercises, "np": np, "quadlab": quadlab}


def _value(node: ast.expr, namespace: dict):
    try:
        return eval(compile(ast.Expression(node), "<exercise>", "eval"), dict(namespace))
    except Exception:  # a notebook variable, such as the learner's answer
        return _UNKNOWN


def _calls(source: str) -> list[ast.Call]:
    """The ``check_...(...)`` calls of a cell, in order (magics dropped)."""
    lines = source.splitlines()
    code = "\n".join(line for line in lines if not line.lstrip().startswith(("%", "!")))
    try:
        tree = ast.parse(code)
    except SyntaxError:
        return []
    calls = [
        node for node in ast.walk(tree)
        if isinstance(node, ast.Call) and _name(node).startswith("check_")
    ]
    return sorted(calls, key=lambda c: (c.lineno, c.col_offset))


def _name(call: ast.Call) -> str:
    return getattr(call.func, "id", None) or getattr(call.func, "attr", None) or ""


def _table_of(check) -> dict:
    """The ``_ANSWERS`` table of the module that defines ``check`` ({} for none)."""
    if not callable(check):
        return {}
    return getattr(importlib.import_module(check.__module__), "_ANSWERS", {})


def answers(call: ast.Call, namespace: dict) -> tuple[str, tuple[float, ...] | None]:
    """The check's name and the right numbers of this call; None when the check has no table
    entry (a build-it check, or a module without a table) or an argument it needs is a
    notebook variable."""
    name = _name(call)
    check = getattr(exercises, name, None)
    table = _table_of(check)
    if name not in table:
        return name, None
    right = table[name]
    args = [_value(a, namespace) for a in call.args]
    kwargs = {k.arg: _value(k.value, namespace) for k in call.keywords if k.arg}
    bound = inspect.signature(check).bind_partial(*args, **kwargs).arguments
    needed = inspect.signature(right).parameters
    given = {k: v for k, v in bound.items() if k in needed}
    if any(v is _UNKNOWN for v in given.values()):
        return name, None
    return name, tuple(float(v) for v in right(**given))


def _texts(cell) -> list[str]:
    """What a reader sees of a cell: a markdown cell's source, a code cell's text outputs."""
    if cell.cell_type == "markdown":
        return [cell.source]
    out = []
    for output in cell.get("outputs", []):
        if "text" in output:
            out.append(output["text"])
        for kind in TEXT_OUTPUTS:
            if kind in output.get("data", {}):
                data = output["data"][kind]
                out.append(data if isinstance(data, str) else "".join(data))
    return out


def find_leaks(nb, name: str = "notebook") -> list[Leak]:
    """Every answer token shown in a cell before the exercise that asks for it."""
    namespace, leaks = _namespace(), []
    for index, cell in enumerate(nb.cells):
        if cell.cell_type != "code" or not CHECK_CALL.search(cell.source):
            continue
        for call in _calls(cell.source):
            check, numbers = answers(call, namespace)
            wanted = [n for n in numbers or () if searched(n)]
            for before in range(index):
                tokens = {tok for text in _texts(nb.cells[before]) for tok, value in
                          numbers_in(text) if any(gives_away(tok, value, n) for n in wanted)}
                leaks += [Leak(name, index, check, tok, before) for tok in sorted(tokens)]
    return leaks


# ---------------------------------------------------------------------------------------------
# The finder finds leaks (synthetic notebooks)
# ---------------------------------------------------------------------------------------------


def _notebook(*cells) -> nbformat.NotebookNode:
    nb = nbformat.v4.new_notebook()
    for kind, text, *outputs in cells:
        if kind == "markdown":
            nb.cells.append(nbformat.v4.new_markdown_cell(text))
        else:
            cell = nbformat.v4.new_code_cell(text)
            cell.outputs = [
                nbformat.v4.new_output("stream", name="stdout", text=o) for o in outputs
            ]
            nb.cells.append(cell)
    return nb


HOVER = exercises.model._right_hover_thrust()[0]
EXERCISE = ("code", "my_hover_thrust = None\ncheck_hover_thrust(my_hover_thrust)")


def test_numbers_are_read_in_every_printed_form():
    text = "a_h = 1.226 N, 10,000 or 1.0e+04 or $10^{4}$ or 10**4; (332, 252); -0.76 m."
    assert [v for _, v in numbers_in(text)] == [1.226, 1e4, 1e4, 1e4, 1e4, 332, 252, -0.76]
    assert [t for t, _ in numbers_in("11.23 1.234 x1.23 1.23.4 v2 3a")] == ["11.23", "1.234"]


def test_what_gives_an_answer_away():
    margin = exercises.obstacles._right_seed_box_margin()[0]  # ln(M - 1) / beta = 0.7600 m
    assert gives_away("0.76", 0.76, margin) and gives_away("0.760", 0.76, margin)
    assert gives_away("1.23", 1.23, HOVER) and gives_away("1.226", 1.226, HOVER)
    assert gives_away("1.471", 1.471, 1.4715) and gives_away("-1.47", -1.47, 1.4715)
    assert gives_away("1.0e+04", 1e4, 1e4) and gives_away("10^4", 1e4, 1e4)
    assert not gives_away("1.2", 1.2, HOVER)  # 2 % off: no one could hand it in
    assert not gives_away("1.6", 1.6, 1.55) and not gives_away("0.27", 0.27, 0.2687)
    assert not searched(4) and not searched(10) and not searched(0) and searched(100)


def test_a_printed_answer_before_its_exercise_is_flagged(tmp_path):
    path = tmp_path / "leaky.ipynb"
    nbformat.write(_notebook(
        ("markdown", "## Hover"),
        ("code", "print(hover_thrust())", f"hover thrust {HOVER:.3f} N\n"),
        ("markdown", "**Exercise.** Compute the hover thrust."),
        EXERCISE,
    ), path)
    leaks = find_leaks(nbformat.read(path, as_version=4), path.name)
    assert [(leak.cell, leak.exercise_cell, leak.check, leak.token) for leak in leaks] == [
        (1, 3, "check_hover_thrust", f"{HOVER:.3f}")]
    assert str(leaks[0]).startswith("leaky.ipynb: cell 1 shows '1.226'")


def test_an_answer_in_the_prose_before_is_flagged_too():
    nb = _notebook(("markdown", f"Each rotor carries {HOVER:.2f} N at hover."), EXERCISE)
    assert [leak.token for leak in find_leaks(nb)] == ["1.23"]


def test_an_answer_after_its_exercise_or_a_different_number_passes():
    nb = _notebook(
        ("markdown", "Each rotor carries 1.5 N at full tilt, and 11.226 is no answer."),
        ("code", "print(0.5 * 9.81)", "4.905\n"),
        EXERCISE,
        ("code", "print(hover_thrust())", f"{HOVER:.4f}\n"),
    )
    assert find_leaks(nb) == []


def test_the_arguments_of_an_exercise_select_its_answer():
    # The bottom switch of the floating cylinder is z_min - buffer_z, not the top's height.
    bottom = exercises.EXERCISE_FLOATING.z_min - quadlab.MPCConfig().buffer_z
    prose = ("markdown", f"The switch is half on at {bottom:.2f} m.")
    call = 'exercises.check_switch_height(my_bottom, EXERCISE_FLOATING, edge="bottom")'
    assert [leak.check for leak in find_leaks(_notebook(prose, ("code", call)))] == [
        "check_switch_height"]
    assert find_leaks(_notebook(prose, ("code", "check_switch_height(my_top)"))) == []


def test_an_argument_that_names_a_notebook_variable_is_not_guessed():
    nb = _notebook(("markdown", "0.45"), ("code", "check_switch_height(answer, my_cylinder)"))
    assert find_leaks(nb) == []


def test_build_it_checks_have_no_number_to_leak():
    nb = _notebook(("markdown", "Anything at all: 1.226, 332, 0.76."),
                   ("code", "def my_rhs(s, a, params):\n    ...\ncheck_rhs(my_rhs)"))
    assert find_leaks(nb) == []


# ---------------------------------------------------------------------------------------------
# The tables agree with their checks
# ---------------------------------------------------------------------------------------------


def _tables():
    for name in exercises.__all__:
        check = getattr(exercises, name)
        table = _table_of(check)
        if name in table:
            yield name, check, table[name]


TABLED = list(_tables())


@pytest.mark.parametrize(("name", "check", "right"), TABLED, ids=[t[0] for t in TABLED])
def test_each_tabled_answer_is_what_its_check_accepts(name, check, right):
    numbers = right()
    answer_params = [p for p in inspect.signature(check).parameters
                     if p not in inspect.signature(right).parameters]
    if len(answer_params) == len(numbers):
        feedback = check(*numbers)
    else:
        feedback = check(numbers if len(numbers) > 1 else numbers[0])
    assert feedback.ok, f"{name}: {feedback.message}"


def test_every_numeric_check_of_notebooks_01_to_05_has_a_table_entry():
    not_numeric = {"check_active_constraint", "check_box_constraint", "check_closed_loop_sample",
                   "check_cylinder_constraint", "check_defects", "check_objective", "check_rhs",
                   "check_riccati_step", "check_warm_start_shift"}
    for module in ("model", "nmpc", "obstacles", "simulation"):
        mod = importlib.import_module(f"quadlab.exercises.{module}")
        numeric = {n for n in mod.__all__ if n.startswith("check_")} - not_numeric
        assert numeric == set(mod._ANSWERS), module


# ---------------------------------------------------------------------------------------------
# The committed notebooks
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "path",
    [
        pytest.param(p, marks=pytest.mark.xfail(
            strict=False, raises=AssertionError,
            reason="shows an exercise's answer before the exercise"))
        if p.name in KNOWN_LEAKS else p
        for p in NOTEBOOKS
    ],
    ids=lambda p: p.name,
)
def test_no_notebook_shows_an_answer_before_its_exercise(path):
    leaks = find_leaks(nbformat.read(path, as_version=4), path.name)
    assert not leaks, "\n".join(map(str, leaks))
