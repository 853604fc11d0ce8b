"""The benchmarks' shared scaffolding (``benchmarks/common.py``, issue 14): the child-process
protocol every script uses and the table renderer its output relies on."""

import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"
sys.path.insert(0, str(BENCH))
import common  # noqa: E402


def test_child_protocol_round_trip():
    """``run_child`` starts bench_euler.py's hidden child mode with a JSON spec and reads its
    JSON back. Catches a script whose ``--child`` parsing or ``child_main`` drifted from the
    shared protocol. Expected steps from the spec: (transient 50 + window 25) / dt 0.01."""
    r = common.run_child(str(BENCH / "bench_euler.py"),
                         {"engine": "numpy", "grid": [2, 3], "window": 25.0})  # fmt: skip
    assert r["steps"] == 7500
    assert 0 < r["setup_mib"] <= r["peak_mib"]
    assert r["peak_source"] in ("VmHWM", "ru_maxrss") and r["wall"] > 0


def test_render_pads_columns_to_the_widest_cell():
    """Every row of a rendered table has the same width, the header's separator included (the
    widest cell of each column sets it; counted by hand for these cells)."""
    text = common.render("T", ["a", "bbb"], [["xx", "y"], ["z", "wwww"]], "note")
    lines = text.splitlines()
    assert lines[0] == "### T" and lines[-1] == "note"
    table = lines[2:6]
    assert table[0] == "| a  | bbb  |" and table[1] == "|----|------|"
    assert {len(x) for x in table} == {13}


def test_repeats_below_one_is_refused():
    with pytest.raises(SystemExit) as e:
        common.parse_args(["--repeats", "0"], "doc", quick_help="q", repeats=3)
    assert e.value.code == 2
