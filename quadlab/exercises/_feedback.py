"""The shared verdict type of the self-checks."""

from __future__ import annotations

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
    """The hint for a learner's function that raised: its exception, named."""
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
