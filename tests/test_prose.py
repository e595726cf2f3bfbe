"""Every number the notebooks' prose quotes is printed by a cell of the same notebook."""

import json
from pathlib import Path

import pytest
from prose import checked_numbers, unprinted_claims  # tests/prose.py

NOTEBOOKS = sorted((Path(__file__).parent.parent / "notebooks").glob("*.ipynb"))


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_the_prose_quotes_only_numbers_its_cells_print(path):
    claims = unprinted_claims(path)
    assert not claims, "numbers no cell prints:\n" + "\n".join(map(str, claims))
    assert checked_numbers(path) > 0


def test_the_check_catches_a_number_no_cell_prints(tmp_path):
    # A notebook whose prose quotes 1150 while its table prints 1167.
    nb = {"cells": [
        {"cell_type": "markdown", "source": ["IPOPT needs 1150 iterations, and 33 at most."],
         "metadata": {}},
        {"cell_type": "code", "source": ["print(1167, 33)"], "metadata": {}, "outputs": [
            {"output_type": "stream", "name": "stdout", "text": ["1167 33\n"]}],
         "execution_count": 1},
    ], "metadata": {}, "nbformat": 4, "nbformat_minor": 5}
    path = tmp_path / "nb.ipynb"
    path.write_text(json.dumps(nb))
    claims = unprinted_claims(path)
    assert [c.text.strip().split()[2] for c in claims] == ["1150"]


def test_rounding_counts_as_printed_but_a_neighbour_does_not(tmp_path):
    nb = {"cells": [
        {"cell_type": "markdown", "source": ["about 29 %, 1.3 times, not 30 % nor 1.4 times"],
         "metadata": {}},
        {"cell_type": "code", "source": ["x"], "metadata": {}, "outputs": [
            {"output_type": "execute_result", "data": {"text/plain": ["(29.3, 1.31)"]},
             "metadata": {}, "execution_count": 1}], "execution_count": 1},
    ], "metadata": {}, "nbformat": 4, "nbformat_minor": 5}
    path = tmp_path / "nb.ipynb"
    path.write_text(json.dumps(nb))
    quoted = sorted(c.text for c in unprinted_claims(path))
    assert len(quoted) == 2 and all(("30" in q or "1.4" in q) for q in quoted)
