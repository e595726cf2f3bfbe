"""The shared verdict type of the self-checks."""

from __future__ import annotations

from dataclasses import dataclass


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
