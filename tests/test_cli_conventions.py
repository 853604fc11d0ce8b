"""Command-line conventions (issue 12, items 1 and 6): the multistability report and
``info`` for any number of alphas / starts / legs, ``--version``, help without arguments,
-q / -v on every verb, no progress bar off a terminal, a quiet broken pipe, fig3's sign
warning and the Euler resolution rule for dt."""

import io
import logging
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

import legjax
from legjax import cli, config, progress
from legjax._version import __version__

ROOT = Path(__file__).parent.parent
QUICK = str(ROOT / "configs" / "quickstart.toml")
FIG2 = str(ROOT / "configs" / "fig2.toml")
PAIR_SETS = ["sweep.vbar=[0.5, 0.9]", "sweep.ic.num=4", "integrate.transient=20.0",
             "integrate.window=40.0", "run.chunk_size=4"]  # fmt: skip


def _sets(sets):
    return [a for s in sets for a in ("--set", s)]


# -- item 1: the multistability report and info on multi-alpha cubes


def _clusters(values, vbar, alpha):
    return xr.Dataset({"clusters": (("alpha", "vbar"), np.array(values))},
                      coords={"alpha": alpha, "vbar": vbar})  # fmt: skip


def test_multistable_report_per_alpha():
    """The bug: the report took ``where(clusters > 1, drop=True).max(axis=0)`` over a
    (alpha, vbar) array: with several alphas the dropped grid holds NaN -> int(NaN) crashed
    ``legjax sweep`` after writing the cube. Expected lines written by hand from the array."""
    ds = _clusters([[1, 2, 1], [1, 1, 1], [3, 1, 2]], [0.5, 0.78, 0.9], [0.5, 1.0, 2.0])
    assert cli.multistable(ds) == [
        "multistable slices (distinct phase clusters) at alpha 0.5: vbar 0.78: 2",
        "multistable slices (distinct phase clusters) at alpha 2: vbar 0.5: 3, vbar 0.9: 2",
    ]
    one = _clusters([[3, 2, 1]], [0.78, 0.85, 0.9], [1.0])  # the README's Fig. 2 wording
    assert cli.multistable(one) == [
        "multistable slices (distinct phase clusters): vbar 0.78: 3, vbar 0.85: 2"
    ]
    assert cli.multistable(_clusters([[1, 1]], [0.1, 0.2], [1.0])) == []
    assert cli.multistable(xr.Dataset()) == []  # pair and theory cubes have no clusters


@pytest.fixture(scope="module")
def c3(tmp_path_factory):
    """The README's multi-alpha network example on a reduced grid, run through the CLI."""
    out = tmp_path_factory.mktemp("c3") / "c3.nc"
    sets = ["sweep.group=contra_m3", "sweep.alpha=[0.5, 1, 2]", "sweep.vbar=[0.64, 0.82]",
            "sweep.ic.num=8", "integrate.transient=30.0", "integrate.window=60.0"]  # fmt: skip
    return out, ["sweep", FIG2, *_sets(sets), "-o", str(out), "-q"]


def test_readme_multi_alpha_network_sweep_reports(c3, capsys):
    """``legjax sweep configs/fig2.toml --set sweep.group=contra_m3 --set 'sweep.alpha=[0.5,
    1, 2]'`` exits 0 (was 1, a traceback), and its report lists exactly the (alpha, vbar)
    slices whose ``clusters`` exceed 1 in the cube it wrote."""
    out, argv = c3
    assert cli.main(argv) == 0, capsys.readouterr().err
    stdout = capsys.readouterr().out
    ds = legjax.open_cube(out)
    want = {(float(a), round(float(v), 3)) for a, v, n in
            zip(*(g.ravel() for g in np.meshgrid(ds.alpha, ds.vbar, indexing="ij")),
                ds.clusters.values.ravel(), strict=True) if n > 1}  # fmt: skip
    got = set()
    for line in stdout.splitlines():
        if line.startswith("multistable"):
            alpha = float(re.search(r"at alpha ([\d.]+)", line).group(1))
            got |= {(alpha, float(v)) for v in re.findall(r"vbar ([\d.]+):", line)}
    assert got == want


def test_info_on_multi_alpha_network_and_pair_cubes(c3, tmp_path, capsys):
    """``info`` lists every alpha (any count), the legs, status counts by the cube's own
    flag meanings; a pair cube with two starts and two alphas too."""
    out, argv = c3
    if not out.exists():
        assert cli.main(argv) == 0
    capsys.readouterr()
    assert cli.main(["info", str(out)]) == 0
    text = capsys.readouterr().out
    assert "  alpha: 3 values: 0.5, 1, 2" in text
    assert "  leg: 5 values: L1, L2, R1, R2, R3" in text
    st = legjax.open_cube(out)["status"].values
    assert f"status: ok {int((st == 0).sum())}," in text
    pair = tmp_path / "p.nc"
    sets = [*PAIR_SETS, "sweep.alpha=[-0.6, -0.3]", 'sweep.ic.start=["retraction", "protraction"]']
    assert cli.main(["sweep", QUICK, *_sets(sets), "-o", str(pair), "-q"]) == 0
    capsys.readouterr()
    assert cli.main(["info", str(pair)]) == 0
    text = capsys.readouterr().out
    assert "  start: 2 values: retraction, protraction" in text
    assert "  alpha: 2 values: -0.6, -0.3" in text


# -- item 6: conventions


def test_version_and_no_arguments(capsys):
    """``--version`` prints the package version (legjax._version) and exits 0; no arguments
    prints the help (usage and every verb) on stderr and exits 2."""
    with pytest.raises(SystemExit) as e:
        cli.main(["--version"])
    assert e.value.code == 0 and capsys.readouterr().out.strip() == f"legjax {__version__}"
    assert cli.main([]) == 2
    err = capsys.readouterr().err
    assert err.startswith("usage: legjax")
    for verb in ("sweep", "theory", "chart", "plot", "info", "compare", "figure", "reproduce"):
        assert verb in err


VERBS = [["sweep", "c.toml"], ["theory", "c.toml"], ["chart", "c.toml"], ["plot", "x.nc"],
         ["info", "x.nc"], ["compare", "a.nc", "b.nc"], ["reproduce"],
         ["figure", "fig3"], ["figure", "gait", "c.toml", "--vbar", "0.5"],
         ["states", "c.toml", "--vbar", "0.5"]]  # fmt: skip


@pytest.mark.parametrize("argv", VERBS, ids=lambda a: "-".join(a[:2]))
def test_every_verb_takes_q_and_v(argv):
    """-q and -v parse on every verb, after it and before it (``legjax -v info``), and count:
    a verb's own default must not erase a global -v."""
    p = cli._parser()
    assert p.parse_args([*argv, "-q"]).quiet == 1
    assert p.parse_args([*argv, "-vv"]).verbose == 2
    assert p.parse_args(["-v", *argv]).verbose == 1


def test_logging_levels_and_no_bar_off_a_terminal(tmp_path, capsys, monkeypatch):
    """Status goes through the ``legjax`` logger: a resumed sweep says "resuming" on stderr,
    not with -q; -v adds debug lines; stderr captured here is no terminal, so no tqdm bar is
    drawn (before: a bar of redraws in every log); on a terminal the bar is made."""
    out = tmp_path / "r.nc"
    argv = ["sweep", QUICK, *_sets(PAIR_SETS), "-o", str(out), "--keep-chunks"]
    assert cli.main(argv) == 0
    err = capsys.readouterr().err
    assert "run/s" not in err and "\r" not in err and "%|" not in err
    for flags, resumed, debug in (([], True, False), (["-q"], False, False), (["-v"], True, True)):
        out.unlink()
        assert cli.main([*argv, *flags]) == 0
        err = capsys.readouterr().err
        assert ("resuming" in err) == resumed, (flags, err)
        assert ("legjax: debug:" in err) == debug, (flags, err)

    class Tty:
        def isatty(self):
            return True

        def write(self, s):
            return len(s)

        def flush(self):
            pass

    args = cli._parser().parse_args(["info", "x.nc"])
    monkeypatch.setattr(sys, "stderr", Tty())
    bar, progress = cli._bar(args, 10, "run", "sweep")
    assert bar is not None and progress is not None
    bar.close()
    args.quiet = 1
    assert cli._bar(args, 10, "run", "sweep") == (None, None)


def test_progress_without_a_terminal_is_a_log_line_a_minute(monkeypatch, caplog):
    """A long chart or sweep whose stderr is a batch job's log (no terminal) showed no
    progress at all for hours. Now ``progress`` logs at most one line per minute with the
    time left at the rate so far; expected values by hand: 5 of 20 rows after 61 s leave 15
    rows, 3 x 61 s = 183 s = "3 min"; none before a minute, none at the end."""
    clock = [100.0]
    monkeypatch.setattr(progress.time, "monotonic", lambda: clock[0])
    monkeypatch.setattr(sys, "stderr", io.StringIO())  # no terminal
    args = cli._parser().parse_args(["info", "x.nc"])
    bar, report = cli._bar(args, 20, "row", "chart")
    assert bar is None
    caplog.set_level(logging.INFO, logger="legjax")
    clock[0] += 30.0
    report(2, 20)
    assert caplog.messages == []
    clock[0] += 31.0
    report(5, 20)
    assert caplog.messages == ["chart: 5/20 rows (25%), 61 s elapsed, about 3 min left"]
    clock[0] += 10.0
    report(6, 20)  # within the minute since the last line
    clock[0] += 100.0
    report(20, 20)  # the command reports its end itself
    assert len(caplog.messages) == 1
    args.quiet = 1
    assert cli._bar(args, 10, "run", "sweep") == (None, None)


def test_broken_pipe_ends_quietly(c3, tmp_path):
    """``legjax info CUBE | head -1``: the reader goes away; before, a BrokenPipeError
    traceback. Now: no traceback, status 141 (128 + SIGPIPE). The pipe's read end is closed
    before the command writes, so the write always fails (no race with ``head``)."""
    out, argv = c3
    if not out.exists():
        assert cli.main(argv) == 0
    env = {**os.environ, "LEGJAX_CPU_DEVICES": "1"}
    p = subprocess.Popen([sys.executable, "-m", "legjax", "info", str(out)], env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)  # fmt: skip
    p.stdout.close()
    err = p.stderr.read().decode()
    assert p.wait(timeout=120) == 141, err
    assert err == ""


def test_fig3_warns_on_the_papers_other_sign(tmp_path, capsys):
    """``legjax figure fig3 --alpha 0.5`` (alpha1 > 0, the paper takes alpha1 <= 0) warns in
    one line, with the same wording as ``sweep``'s config warning; a paper-sign alpha draws
    silently; -q keeps warnings."""
    png = str(tmp_path / "f.png")
    assert cli.main(["figure", "fig3", "--alpha", "0.5", "-o", png, "-q"]) == 0
    lines = capsys.readouterr().err.strip().splitlines()
    with pytest.warns(UserWarning) as w:
        config.from_dict({"sweep": {"alpha": [0.5], "vbar": [0.9], "ic": {"num": 2}}})
    sweep_text = str(w[0].message).removeprefix("sweep.alpha")
    assert lines == [f"legjax: warning: --alpha{sweep_text}"]
    assert cli.main(["figure", "fig3", "--alpha", "-0.5", "-o", png]) == 0
    assert capsys.readouterr().err == ""


@pytest.mark.parametrize(
    "D, vbar_max, window, ok, bad",
    [
        # M2 window c IAEP / (vbar v_p) = 0.1 / 1, over k = 5 steps: dt <= 0.02
        (2.0, 1.0, 0.1, 0.02, 0.0201),
        # no M2: min(D/v_p, D/(vbar v_p)) = min(2, 2) / 5 = 0.4
        (2.0, 1.0, None, 0.4, 0.41),
        # slow runs: protraction D/v_p = 2 is the shortest (retraction 8): 0.4 again
        (2.0, 0.25, None, 0.4, 0.41),
        # fast runs: retraction D/(vbar v_p) = 2/4 = 0.5 -> 0.1
        (2.0, 4.0, None, 0.1, 0.11),
    ],
)
def test_dt_resolution_rule(D, vbar_max, window, ok, bad):
    """The rule of docs/config.md, dt <= min(D/v_p, D/(vbar v_p), c IAEP/|v_r|) / 5, at its
    boundary; the expected bounds are worked by hand above each case (v_p = 1)."""
    assert config.STEPS_PER_PHASE == 5
    config.check_resolution(ok, D, 1.0, vbar_max, window)
    with pytest.raises(config.ConfigError, match=r"^integrate\.dt = .* too coarse"):
        config.check_resolution(bad, D, 1.0, vbar_max, window)


def test_coarse_dt_refused_in_one_line_and_shipped_configs_pass(tmp_path, capsys):
    """dt = 0.5 (50 and 100 s are whole steps of it, so only resolution can object) is
    refused with exit 2 and one line naming integrate.dt; every shipped sweep config keeps
    the paper's dt = 0.01; the exact method has no step and is not checked."""
    never = tmp_path / "never.nc"
    assert cli.main(["sweep", QUICK, "--set", "integrate.dt=0.5", "-o", str(never)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "integrate.dt = 0.5" in err[0] and "shortest phase" in err[0]
    assert not never.exists()
    for path in sorted((ROOT / "configs").glob("*.toml")):
        if "[chart]" not in path.read_text():
            assert legjax.load_config(path).dt == 0.01, path
    config.from_dict({"integrate": {"method": "exact", "dt": 0.5}})
