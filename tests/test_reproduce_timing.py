"""The timing table ``legjax reproduce`` prints at its end (issue 16 item 3)."""

from legjax import reproduce


def test_timing_table_lists_every_figure_and_the_total(tmp_path):
    """From a hand-written ``timings.txt`` (the format ``reproduce`` writes: figure, seconds,
    panel names, tab-separated): one row per figure in order, its panel count, and the total
    of the seconds summed by hand (12.5 + 0.5 + 100.0 = 113.0 s, 4 panels). Catches a table
    that drops or reorders figures or sums the wrong column."""
    (tmp_path / "timings.txt").write_text(
        "Fig. 2\t12.5 s\tfig2_L1.png fig2_L2.png\nFig. 3\t0.5 s\tfig3_A-E.png\n"
        "Fig. 6A\t100.0 s\tfig6_A.png\n"
    )
    lines = reproduce.timing_table(tmp_path).splitlines()
    assert lines[2:] == ["| Fig. 2 | 12.5 | 2 |", "| Fig. 3 | 0.5 | 1 |", "| Fig. 6A | 100.0 | 1 |",
                         "| **total** | **113.0** | 4 |"]  # fmt: skip
