"""``legjax reproduce --quick``'s own chart overrides (``reproduce.QUICK_CHART``,
``QUICK_CHART_M3``), which the panel tests replace by tiny ones (``TINY_QUICK_CHART``), still
apply to the shipped chart configs. The reference: the numbers written in the overrides."""

import pytest

from legjax import reproduce
from legjax.theory import chart


@pytest.mark.parametrize("mechanism", [1, 2, 3])
def test_the_quick_chart_overrides_load_and_set_their_grid(mechanism):
    """Bug caught: a key or value of the quick overrides that the chart config rejects or
    ignores (only ``reproduce --quick`` itself would meet it, since the panel tests patch the
    overrides out): loaded here without computing a cell."""
    sets = reproduce.QUICK_CHART if mechanism < 3 else reproduce.QUICK_CHART_M3
    cfg = chart.load_chart_config(reproduce.CONFIGS / f"chart_m{mechanism}.toml", sets)
    want = dict(s.split("=") for s in sets)
    assert cfg.mechanism == mechanism
    assert len(cfg.vbar) == int(want["chart.vbar.num"])
    assert len(cfg.alpha) == int(want["chart.alpha.num"])
    assert cfg.nx == int(want["chart.nx"]) and cfg.n_max == int(want["chart.n_max"])
    if "chart.workers" in want:
        assert cfg.workers == int(want["chart.workers"])
