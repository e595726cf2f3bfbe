"""The numbers a notebook's prose quotes, held to the numbers its own cells print.

Every number in a markdown cell must appear in a code cell or an output of the same notebook,
up to its printed rounding: the prose's ``1.3`` is covered by a printed ``1.31``, its ``29 %`` by
a printed ``29.3``, but not by ``30.1``. The exceptions are few and named (:data:`EXCEPTIONS`):

- equation constants: numbers inside LaTeX math (``$...$``, ``$$...$$``);
- citations: a year (1900-2099) and an issue or pull-request number (``#201``);
- references into the course: the number of a notebook, section (a heading's), step, exercise
  or cell;
- small counts written as digits, 0 to 10 ("two pillars" or "2 pillars" alike).
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

EXCEPTIONS = ("math", "citation", "course reference", "small count")

_NUMBER = re.compile(r"(?<![\w.])[-−]?\d+(?:[.,]\d+)*(?:\.\d+)?(?:[eE][-+−]?\d+)?(?![\w])")
_MATH = re.compile(r"\$\$.*?\$\$|\$[^$\n]*?\$|\\\(.*?\\\)|\\\[.*?\\\]", re.S)
_CODE_SPAN = re.compile(r"`[^`\n]*`")
_LINK_TARGET = re.compile(r"\]\([^)]*\)")
_CITATION = re.compile(r"#\d+|\b(?:19|20)\d\d\b")
_HEADING = re.compile(r"^#+\s*[\d.]+", re.M)
_COURSE_REF = re.compile(
    r"\b(?:notebooks?|sections?|steps?|exercises?|cells?|part|chapter|figure|table|issue)s?"
    r"\s+\d+(?:\s*(?:,|and|-|to|or)\s*\d+)*|\b\d\d_\w+",
    re.I,
)


@dataclass(frozen=True)
class Claim:
    """A number of the prose that no cell of its notebook prints."""

    notebook: str
    cell: int
    text: str

    def __str__(self) -> str:
        return f"{self.notebook} cell {self.cell}: {self.text!r}"


def _value(text: str) -> tuple[float, int] | None:
    """The number and its decimals (negative for a round number's trailing zeros ignored)."""
    t = text.replace("−", "-").replace(",", "")
    try:
        value = float(t)
    except ValueError:
        return None
    mantissa = re.split(r"[eE]", t)[0]
    decimals = len(mantissa.split(".")[1]) if "." in mantissa else 0
    if "e" in t.lower():
        exponent = int(re.split(r"[eE]", t)[1])
        decimals -= exponent
    return value, decimals


def _printed_numbers(nb: dict) -> list[float]:
    """Every number in the code and the outputs of a notebook."""
    texts = []
    for cell in nb["cells"]:
        if cell["cell_type"] != "code":
            continue
        texts.append("".join(cell["source"]))
        for out in cell.get("outputs", []):
            if "text" in out:
                texts.append("".join(out["text"]))
            for kind in ("text/plain", "text/markdown", "text/html", "text/latex"):
                if kind in out.get("data", {}):
                    texts.append("".join(out["data"][kind]))
    numbers = []
    for text in texts:
        for m in re.finditer(r"[-−]?\d+(?:\.\d+)?(?:[eE][-+−]?\d+)?", text.replace(",", "")):
            got = _value(m.group())
            if got is not None:
                numbers.append(got[0])
    return numbers


def _covered(value: float, decimals: int, printed: list[float]) -> bool:
    """Whether a printed number rounds to the prose's number at the prose's precision."""
    half = 0.5 * 10.0 ** (-decimals)
    tol = half * (1 + 1e-9) + 1e-12
    return any(abs(abs(p) - abs(value)) <= tol for p in printed)


def _prose(source: str) -> str:
    """The markdown with the exempt parts blanked out."""
    for pattern in (_MATH, _CODE_SPAN, _LINK_TARGET, _HEADING, _CITATION, _COURSE_REF):
        source = pattern.sub(" ", source)
    return source


def unprinted_claims(path: Path) -> list[Claim]:
    """The numbers of a notebook's markdown that none of its cells prints."""
    nb = json.loads(Path(path).read_text())
    printed = _printed_numbers(nb)
    claims = []
    for i, cell in enumerate(nb["cells"]):
        if cell["cell_type"] != "markdown":
            continue
        for m in _NUMBER.finditer(_prose("".join(cell["source"]))):
            got = _value(m.group())
            if got is None:
                continue
            value, decimals = got
            if value == int(value) and 0 <= abs(value) <= 10 and decimals <= 0:
                continue  # a small count
            if not _covered(value, decimals, printed):
                start = max(0, m.start() - 30)
                context = _prose("".join(cell["source"]))[start:m.end() + 20].replace("\n", " ")
                claims.append(Claim(Path(path).name, i, context))
    return claims


def checked_numbers(path: Path) -> int:
    """How many numbers of the notebook's prose the check holds to its outputs."""
    nb = json.loads(Path(path).read_text())
    count = 0
    for cell in nb["cells"]:
        if cell["cell_type"] == "markdown":
            for m in _NUMBER.finditer(_prose("".join(cell["source"]))):
                got = _value(m.group())
                if got and not (got[0] == int(got[0]) and abs(got[0]) <= 10 and got[1] <= 0):
                    count += 1
    return count
