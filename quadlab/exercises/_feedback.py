"""The shared verdict type of the self-checks, and the rules every check follows.

- A check says "Right." or gives a hint that names the slip; it never states the answer, a
  formula, or the direction of the error ("too high").
- Numeric answers are right within one tolerance, :data:`RTOL`.
- A build-it check runs the learner's function while the package's own version of that piece is
  unavailable (:func:`without`), and says so if the function calls it.
- An error of the learner's function is named as such (:func:`raised`); a result of the wrong
  form gets a hint (:func:`returned`), never an error raised by the check itself.
- The test vehicles of a build-it check differ in every parameter.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from .._validate import real


@dataclass(frozen=True)
class Feedback:
    """The verdict of a self-check: ``ok`` and a message that never contains the answer."""

    ok: bool
    message: str

    def __bool__(self) -> bool:
        return self.ok

    def __repr__(self) -> str:
        return self.message

    def _repr_html_(self) -> str:
        colour = "#1a7f37" if self.ok else "#9a6700"
        return f'<span style="color:{colour}"><b>{self.message}</b></span>'


def verdict(ok: bool, hint: str) -> Feedback:
    """'Right.' when ok, else the hint."""
    return Feedback(True, "Right.") if ok else Feedback(False, f"Not yet. Hint: {hint}")


FILL_IN = Feedback(False, "Replace None with your answer, then run this cell again.")
"""What every check says to an answer that is still the placeholder None."""


def as_number(answer, what: str) -> float:
    """A single finite number from the student's answer, or ``ValueError`` naming ``what``.

    Strings and bools are refused (``"1.2"`` or ``True`` is a typing slip, not an answer); a
    0-d numpy array, as a numpy reduction may return, counts as its number.
    """
    if isinstance(answer, np.ndarray) and answer.shape == ():
        answer = answer[()]
    return real(what, answer)


def as_count(answer, what: str) -> int:
    """A single whole number from the student's answer, or ``ValueError`` naming ``what``.

    A float that is a whole number (``20.0``) counts as that number.
    """
    value = as_number(answer, what)
    if not value.is_integer():
        raise ValueError(f"{what} must be a whole number, got {answer!r}")
    return int(value)


def raised(exc: Exception) -> Feedback:
    """The hint for a learner's function that raised: its exception, named (or, if it called
    a piece of the package the exercise asks it to build, that)."""
    if isinstance(exc, PackageCalled):
        return called_package(exc)
    return verdict(False, f"your function raised {type(exc).__name__}: {exc}")


def close(a: float, b: float, rtol: float, atol: float = 1e-9) -> bool:
    """|a - b| <= atol + rtol |b|."""
    return abs(a - b) <= atol + rtol * abs(b)


def learner_function(check: str, fn, signature: str) -> bool:
    """Whether the learner handed ``check`` a function: False for the placeholder None, True for
    a callable, and ``ValueError`` naming the check and the expected signature otherwise."""
    if fn is None:
        return False
    if not callable(fn):
        raise ValueError(f"{check} needs a function {signature}, got {type(fn).__name__}")
    return True


# ---------------------------------------------------------------------------------------------
# The rules every check shares
# ---------------------------------------------------------------------------------------------

RTOL = 5e-3
"""The one tolerance of the numeric checks: a number within 0.5 % of the right one is right
(three significant digits suffice), with 1e-9 absolute for a right answer of zero. A count is
right only when it is exact. Floats and ints are both accepted wherever a number is asked."""


def is_right(value: float, right: float) -> bool:
    """Whether ``value`` is ``right`` by the one rule :data:`RTOL`."""
    return close(value, right, RTOL)


class PackageCalled(Exception):
    """The learner's function called the package's own implementation of the piece it builds."""


class _Tripwire:
    """Stands in for a package object while a learner's function runs; calling it raises."""

    def __init__(self, name: str) -> None:
        self.name = name

    def __call__(self, *args, **kwargs):
        raise PackageCalled(self.name)

    def __getattr__(self, attr: str):
        raise PackageCalled(self.name)


def without(fn, *pieces) -> _Unavailable:
    """A context in which the package objects ``pieces`` are unavailable to the learner's
    ``fn``: every global name of ``fn`` bound to one of them, and every module attribute of
    quadlab that holds one, is a tripwire that raises :class:`PackageCalled` when used.

    The check computes its own reference answers outside the context (or holds the objects
    under private names, which are left alone).
    """
    return _Unavailable(fn, pieces)


class _Unavailable:
    def __init__(self, fn, pieces) -> None:
        self._fn, self._pieces = fn, pieces
        self._undo: list = []

    def __enter__(self) -> _Unavailable:
        import sys

        targets = {id(p): getattr(p, "__qualname__", repr(p)) for p in self._pieces}
        spaces = [getattr(self._fn, "__globals__", {})]
        spaces += [vars(m) for name, m in list(sys.modules.items())
                   if name.startswith("quadlab") and m is not None]
        for space in spaces:
            for key, value in list(space.items()):
                if id(value) in targets and not key.startswith("_"):
                    self._undo.append((space, key, value))
                    space[key] = _Tripwire(targets[id(value)])
        return self

    def __exit__(self, *exc) -> None:
        for space, key, value in reversed(self._undo):
            space[key] = value
        self._undo.clear()


def called_package(exc: PackageCalled) -> Feedback:
    """The verdict on a build-it answer that called the package's own version of the piece."""
    return verdict(False, f"your function calls quadlab's own {exc.args[0]}: the exercise is to "
                   "write that piece yourself, with numpy or casadi.")


def returned(out, expected: str) -> Feedback:
    """The hint for a learner's function whose result does not have the expected form: what it
    returned and what the check expects, never an error of the check's own."""
    kind = type(out).__name__
    size = f" of length {len(out)}" if isinstance(out, (tuple, list)) else ""
    return verdict(False, f"your function returned a {kind}{size}; return {expected}.")


# ---------------------------------------------------------------------------------------------
# The package's pieces made unavailable: methods too
# ---------------------------------------------------------------------------------------------


def _method_tripwire(name: str):
    def unavailable(*args, **kwargs):
        raise PackageCalled(name)

    unavailable.__qualname__ = name
    return unavailable


@contextlib.contextmanager
def methods_unavailable(methods: Iterable[tuple[type, str]]):
    """A context in which each method ``(cls, name)`` of the package raises
    :class:`PackageCalled` naming ``cls.name``: what :func:`without` does for functions and
    module attributes, for the methods a learner's function might call on an object it is
    handed."""
    undo = []
    try:
        for cls, name in methods:
            undo.append((cls, name, cls.__dict__[name]))
            setattr(cls, name, _method_tripwire(f"{cls.__name__}.{name}"))
        yield
    finally:
        for cls, name, original in reversed(undo):
            setattr(cls, name, original)


@contextlib.contextmanager
def unavailable(fn: Callable, pieces: Iterable = (), methods: Iterable[tuple[type, str]] = ()):
    """``without(fn, *pieces)`` and :func:`methods_unavailable` together."""
    with without(fn, *pieces), methods_unavailable(methods):
        yield


def as_labels(answer, labels, kind: str) -> set[str]:
    """The set of labels in a learner's answer (``"AC"``, ``"A, C"`` or ``{"A", "C"}``), each
    one of ``labels``; ``ValueError`` naming ``kind`` for anything else."""
    if isinstance(answer, str):
        items = [c for c in answer.upper() if not c.isspace() and c not in ",;"]
    elif isinstance(answer, Iterable):
        items = []
        for item in answer:
            if not isinstance(item, str):
                raise ValueError(f"The answer must hold labels such as 'A', got {item!r}")
            items.append(item.strip().upper())
    else:
        raise ValueError(f"The answer must be labels such as {{'A', 'C'}}, got {answer!r}")
    unknown = sorted(set(items) - set(labels))
    if unknown:
        raise ValueError(f"Unknown labels {unknown}; the {kind} are labelled {', '.join(labels)}")
    return set(items)
