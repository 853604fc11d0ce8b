"""The numbers of docs/reproduction.md's "measured agreement" column: each is asserted, with the
precision written there, by a cited test or here, or stands in a clause "measured by
`<command>`" (docs/reproduction.md, introduction). Here they are parsed from the file and
recomputed from closed forms or quick library calls, so an edit of the report that changes one
of them, or a library change that moves one, fails a test."""

import ast
import math
import re
from pathlib import Path

import numpy as np
import pytest

from legjax import theory

ROOT = Path(__file__).resolve().parents[1]
TEXT = (ROOT / "docs" / "reproduction.md").read_text()
# a measurement-like number: two or more decimals, scientific notation, or a percentage
NUMBER = re.compile(r"(?<![\w.])-?(?:\d+\.\d{2,}|\d+(?:\.\d+)?e-?\d+|\d+(?:\.\d+)? ?%)")


def _rows() -> dict[int, list[str]]:
    out = {}
    for r in TEXT.splitlines():
        if re.match(r"\| \d+ \|", r):
            cells = [c.strip() for c in re.split(r"(?<!\\)\|", r)[1:-1]]
            out[int(cells[0])] = cells
    return out


ROWS = _rows()


def _get(row: int, pattern: str) -> tuple[str, ...]:
    m = re.search(pattern, ROWS[row][4])
    assert m, (row, pattern)
    return m.groups()


def _same(doc: str, value: float) -> bool:
    """``doc`` equals ``value`` rounded to the decimals written in ``doc``."""
    s = doc.replace("%", "").strip()
    if "e" in s:
        return math.isclose(float(s), value, rel_tol=1e-9)
    decimals = len(s.split(".")[1]) if "." in s else 0
    return round(value, decimals) == float(s)


def _max_diff(medians, closed):
    return max(abs(float(m) - round(c, 4)) for m, c in zip(medians, closed, strict=True))


SPEEDS = (0.3, 0.6, 0.9)
G = (math.sqrt(5) - 1) / 2


def _closed_forms():
    """(row, pattern, expected values): recomputed from the paper's closed forms (eqs. 3, 11,
    the discussion's phases, the step counts of Sects. 3-4) or from the doc's own measured
    numbers (a max |diff| is the largest difference of the numbers it summarises)."""
    l2 = _get(6, r"median phase (\S+) / (\S+) / (\S+) at")
    l1 = _get(7, r"medians (\S+) / (\S+) / (\S+),")
    half = [v / (v + 1) for v in SPEEDS]
    full = [2 * v / (v + 1) for v in SPEEDS]
    yield 6, r"vbar/\(vbar\+1\) = (\S+) / (\S+) / (\S+);", half
    yield 6, r"max \\\|diff\\\| (\S+) \(within", [_max_diff(l2, half)]
    yield 7, r"2 vbar/\(vbar\+1\) = (\S+) / (\S+) / (\S+);", full
    yield 7, r"max \\\|diff\\\| (\S+) \(within", [_max_diff(l1, full)]
    yield 53, r"max \\\|diff\\\| (\S+)\)", [_max_diff(l1, full)]
    yield 10, r"dt = (\S+) of the Euler path", [2 * (2 + 0.5 + 1 / 0.5) * 1e-4]
    yield 23, r"printed \((\S+), 1 - sqrt5\)", [G]
    yield 32, r"on for (\S+) \+- 2 dt at vbar = 0.5", [1.0 * 0.1 / 0.5]  # IAEP c / |v_r|
    # v (v + 1) > 1 from the golden section on; its value at 0.9
    yield 52, r"exceeds 1 from vbar = (\S+) \((\S+) at 0.9\)", [G, 0.9 * 1.9]
    # Sect. 3 end: ceil(-D v / (alpha1 (v + 1))) at v = 0.6; Sect. 4 (corrected, misprint 5):
    # ceil((IAEP c + alpha2) / (alpha2 (v + 1)))
    yield (
        28,
        r"max steps (\d+), (\d+), (\d+)$",
        [math.ceil(-2 * 0.6 / (a * 1.6) - 1e-12) for a in (-0.3, -0.1, -0.03)],
    )
    yield (
        39,
        r"max steps (\d+), (\d+), (\d+) \(",
        [math.ceil((0.1 + a) / (a * 1.6) - 1e-12) for a in (0.1, 0.05, 0.02)],
    )
    # Fig. 6 protocol: the paper's 50 speeds in [0.1, 1], region I (phi* defined) above 0.25
    yield 49, r"(\d+) of the 50 slices defined", [int(np.sum(np.linspace(0.1, 1, 50) > 0.25))]


def _library():
    """(row, pattern, expected values) from quick library calls."""
    d = theory.density((1, 2), 0.9, (-0.5, 0.25), "retraction")
    yield 55, r"(\S+ %) of retraction starts", [100 * float(d.atoms[:, 1].sum())]


CHECKS = [*_closed_forms(), *_library()]
INPUTS = {21: {"0.95"}, 34: {"0.45"}, 43: {"0.45"}}  # speeds a row was evaluated at


@pytest.mark.parametrize("row,pattern,expected", CHECKS, ids=[f"row{c[0]}" for c in CHECKS])
def test_report_number_is_recomputed(row, pattern, expected):
    """The doc's number(s) equal the independent recomputation at the precision written."""
    doc = _get(row, pattern)
    assert len(doc) == len(expected)
    for d, e in zip(doc, expected, strict=True):
        assert _same(d, float(e)), (row, d, e)


def _cited_source(cell: str) -> str:
    src = []
    for file, name in re.findall(r"tests/((?:\w+/)?test_\w+\.py)::(test_\w+)", cell):
        text = (ROOT / "tests" / file).read_text()
        src += [ast.get_source_segment(text, n) for n in ast.parse(text).body
                if isinstance(n, ast.FunctionDef) and n.name == name]  # fmt: skip
    return "\n".join(src)


def test_every_measured_number_is_asserted_or_marked():
    """Each measurement-like number of the "measured agreement" column is recomputed here, is an
    input speed of its row, appears in the source of a test the row cites (a tolerance or
    expected value), or stands in a clause (between "; ") that names the command that measured
    it. Catches a number added or changed without a check or a command: the staleness the
    report's introduction rules out."""
    checked = {}
    for row, pattern, _ in CHECKS:
        checked.setdefault(row, set()).update(g.replace(" ", "") for g in _get(row, pattern))
    bad = []
    for row, cells in ROWS.items():
        body = _cited_source(cells[6])
        for clause in cells[4].split("; "):
            if "measured by `" in clause:
                continue
            for num in NUMBER.findall(clause):
                lit = num.replace(" ", "")
                if lit in checked.get(row, ()) or lit in INPUTS.get(row, ()):
                    continue
                if lit.rstrip("%") not in body:
                    bad.append((row, num, clause[:60]))
    assert not bad, bad
