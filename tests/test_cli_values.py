"""Option values of the command line that once gave a wrong result with exit status 0 or a
traceback: each must be one line on stderr, exit status 2, nothing written."""

import math
from pathlib import Path

import pytest
from conftest import small_cfg

import legjax
from legjax import cli
from legjax.cube.io import CubeError
from legjax.plot.density import select

ROOT = Path(__file__).parent.parent
QUICK = str(ROOT / "configs/quickstart.toml")


@pytest.fixture(scope="module")
def cube_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("cube") / "c.nc"
    legjax.write_cube(legjax.run_sweep(small_cfg(sweep={"ic": {"num": 4}})), path)
    return path


def _refused(capsys, argv, *words):
    try:
        rc = cli.main(argv)
    except SystemExit as e:  # argparse's own errors (the same one-line contract)
        rc = e.code
    assert rc == 2
    io = capsys.readouterr()
    assert io.out == "" and io.err.count("\n") == 1 and io.err.startswith("legjax: error:")
    for w in words:
        assert w in io.err, (w, io.err)


@pytest.mark.parametrize("opt", ["--vbar", "--alpha"])
@pytest.mark.parametrize("value", ["nan", "inf", ","])
def test_plot_selection_nan_or_empty_is_refused(cube_path, tmp_path, capsys, opt, value):
    """``plot --vbar nan`` drew the cube's first speed (argmin over NaN distances is 0, and
    ``NaN > tol`` is False); ``--vbar ,`` drew empty panels."""
    out = tmp_path / "p.png"
    _refused(capsys, ["plot", str(cube_path), opt, value, "-o", str(out)], opt)
    assert not out.exists()


def test_select_refuses_nan_in_the_library(cube_path):
    ds = legjax.open_cube(cube_path)
    assert float(ds.vbar[0]) == 0.3  # what NaN used to select
    with pytest.raises(CubeError, match="vbar nan"):
        select(ds, vbar=[math.nan])


@pytest.mark.parametrize(
    "extra", [["--vbar", "nan"], ["--vbar", "0.5", "--alpha", "nan"], ["--vbar", "inf"]]
)
def test_states_non_finite_speed_or_alpha_is_refused(capsys, extra):
    """``states --vbar nan`` printed "0 attracting ... unresolved 1.00" with exit status 0
    (``min(vbar) <= 0`` is False for NaN)."""
    _refused(capsys, ["states", QUICK, "--starts", "2", *extra], extra[-2])


def test_states_negative_seed_is_one_line(capsys):
    """numpy's default_rng([-1, i]) raised ValueError: a traceback."""
    _refused(capsys, ["states", QUICK, "--vbar", "0.5", "--starts", "2", "--seed", "-1"], "--seed")


@pytest.mark.parametrize(
    "extra, word",
    [(["--duration", "1e12"], "duration"), (["--t-start", "1e9"], "t_start + duration")],
)
def test_gait_huge_times_are_refused_before_integrating(tmp_path, capsys, extra, word):
    """``figure gait --duration 1e12`` asked XLA for 6e14 bytes (RESOURCE_EXHAUSTED
    traceback); ``--t-start 1e9`` integrated 1e11 steps (hours) before failing or drawing."""
    out = tmp_path / "g.png"
    argv = ["figure", "gait", str(ROOT / "configs/fig2.toml"), "--vbar", "0.5", "-o", str(out)]
    _refused(capsys, [*argv, *extra], word)
    assert not out.exists()
