"""The shared verdict type of the self-checks."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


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
    """A single finite number from the student's answer, or ``ValueError`` naming ``what``."""
    # Strings parse as floats in numpy ("1.2" -> 1.2), so reject them before converting.
    if isinstance(answer, (str, bytes, bool, np.bool_)):
        raise ValueError(f"{what} must be a number, got a {type(answer).__name__}")
    try:
        value = np.asarray(answer, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{what} must be a number, got a {type(answer).__name__}") from exc
    if value.shape != () or not math.isfinite(value):
        raise ValueError(f"{what} must be a single finite number, got {answer!r}")
    return float(value)


def as_count(answer, what: str) -> int:
    """A single whole number from the student's answer, or ``ValueError`` naming ``what``."""
    if isinstance(answer, (str, bytes, bool, np.bool_)):
        raise ValueError(f"{what} must be a whole number, got a {type(answer).__name__}")
    try:
        value = np.asarray(answer, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{what} must be a whole number, got a {type(answer).__name__}") from exc
    if value.shape != () or not math.isfinite(value) or value != round(float(value)):
        raise ValueError(f"{what} must be a single whole number, got {answer!r}")
    return round(float(value))


def close(a: float, b: float, rtol: float, atol: float = 1e-9) -> bool:
    """|a - b| <= atol + rtol |b|."""
    return abs(a - b) <= atol + rtol * abs(b)
