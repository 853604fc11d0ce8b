"""Output paths of the command line: refused before any work when they cannot be written as
asked, and never over an input or a result of another kind (each a bug once)."""

import shutil
from pathlib import Path

import pytest
from conftest import small_cfg

import legjax
from legjax import cli

ROOT = Path(__file__).parent.parent


@pytest.fixture(scope="module")
def cube_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("cube") / "c.nc"
    legjax.write_cube(legjax.run_sweep(small_cfg(sweep={"ic": {"num": 4}})), path)
    return path


def _one_line(capsys, *words):
    io = capsys.readouterr()
    assert io.err.count("\n") == 1 and io.err.startswith("legjax: error:"), io.err
    assert "Traceback" not in io.err
    for w in words:
        assert w in io.err, (w, io.err)
    return io


def test_compare_refuses_a_non_image_output_before_its_table(cube_path, tmp_path, capsys):
    """``compare A B -o c.txt`` printed the table, then a matplotlib ValueError traceback."""
    out = tmp_path / "c.txt"
    assert cli.main(["compare", str(cube_path), str(cube_path), "-o", str(out)]) == 2
    io = _one_line(capsys, "c.txt", "not an image")
    assert io.out == "" and not out.exists()


def test_figure_without_a_suffix_is_refused_not_misreported(tmp_path, capsys, monkeypatch):
    """``figure fig3 -o NAME`` wrote NAME.png (matplotlib's default format) and printed
    ``wrote NAME``: a path that does not exist."""
    monkeypatch.chdir(tmp_path)
    assert cli.main(["figure", "fig3", "-o", "myfig"]) == 2
    _one_line(capsys, "myfig", "not an image")
    assert list(tmp_path.iterdir()) == []


def test_gait_refuses_its_config_as_output(tmp_path, capsys):
    """``figure gait CFG -o CFG`` was a matplotlib traceback (format 'toml')."""
    cfg = shutil.copy(ROOT / "configs/quickstart.toml", tmp_path / "q.toml")
    before = Path(cfg).read_bytes()
    assert cli.main(["figure", "gait", str(cfg), "--vbar", "0.5", "-o", str(cfg)]) == 2
    _one_line(capsys, "q.toml")
    assert Path(cfg).read_bytes() == before


@pytest.mark.parametrize("verb", ["sweep", "theory"])
def test_output_equal_to_the_config_is_refused_even_with_overwrite(tmp_path, capsys, verb):
    """``sweep CFG -o CFG --overwrite`` replaced the config with the cube."""
    cfg = Path(shutil.copy(ROOT / "configs/quickstart.toml", tmp_path / "q.toml"))
    before = cfg.read_bytes()
    argv = [verb, str(cfg), "-q", "-o", str(tmp_path / "." / "q.toml"), "--overwrite"]
    assert cli.main([*argv, "--set", "sweep.vbar=[0.5]", "--set", "sweep.ic.num=2"]) == 2
    _one_line(capsys, "q.toml", "is the config")
    assert cfg.read_bytes() == before


def test_states_never_replaces_a_config_or_a_cube(cube_path, tmp_path, capsys):
    """``states CFG -o FILE`` wrote its dataset over any FILE: the config it read, a sweep
    cube (a lost result), after the work."""
    cfg = Path(shutil.copy(ROOT / "configs/quickstart.toml", tmp_path / "q.toml"))
    cube = Path(shutil.copy(cube_path, tmp_path / "cube.nc"))
    for target in (cfg, cube):
        before = target.read_bytes()
        argv = ["states", str(cfg), "--vbar", "0.5", "--starts", "2", "-o", str(target)]
        assert cli.main(argv) == 2
        _one_line(capsys, target.name)
        assert target.read_bytes() == before


def test_states_writes_into_a_new_folder_and_replaces_its_own_file(tmp_path, capsys):
    """``states -o new/dir/s.nc`` computed, then failed (h5py: no such directory) and lost
    the result; an earlier states file is still replaced (the documented rerun)."""
    cfg = ROOT / "configs/quickstart.toml"
    out = tmp_path / "new" / "dir" / "s.nc"
    for vbar in ("0.5", "0.5,0.6"):
        argv = ["states", str(cfg), "--vbar", vbar, "--starts", "2", "-o", str(out), "-q"]
        assert cli.main(argv) == 0
        assert f"wrote {out}" in capsys.readouterr().out
        ds = legjax.open_cube(out)
        assert list(ds.vbar.values) == [float(v) for v in vbar.split(",")]
    assert sorted(p.name for p in out.parent.iterdir()) == ["s.nc"]  # no temporary left


def test_cube_with_corrupt_metadata_is_one_line(cube_path, tmp_path, capsys):
    """h5py raises RuntimeError (not OSError) on a bad metadata checksum: a traceback."""
    data = bytearray(cube_path.read_bytes())
    i = data.find(b"config_hash")  # the name of a root attribute: its header's checksum fails
    assert i > 0
    data[i] ^= 0x20
    bad = tmp_path / "bad.nc"
    bad.write_bytes(bytes(data))
    for verb in (["info"], ["plot"], ["compare", str(cube_path)]):
        assert cli.main([*verb, str(bad)]) == 2
        _one_line(capsys, "bad.nc", "not a readable")


def test_reproduce_into_a_file_is_one_line(tmp_path, capsys):
    """``reproduce -o FILE`` was a FileExistsError traceback from mkdir."""
    f = tmp_path / "afile"
    f.write_text("keep")
    assert cli.main(["reproduce", "--quick", "-q", "-o", str(f)]) == 2
    _one_line(capsys, "afile")
    assert f.read_text() == "keep"


def test_dry_run_with_overwrite_does_not_call_the_cube_up_to_date(tmp_path, capsys):
    """``sweep --dry-run --overwrite`` over this config's own cube said "it is up to date"
    (the sweep would recompute it); and a one-chunk sweep logged "estimated 0 s for the
    other 0 runs"."""
    out = tmp_path / "o.nc"
    sets = ["--set", "sweep.vbar=[0.5]", "--set", "sweep.ic.num=2", "-o", str(out)]
    assert cli.main(["sweep", str(ROOT / "configs/quickstart.toml"), *sets]) == 0
    assert "other 0 runs" not in capsys.readouterr().err
    assert cli.main(["sweep", str(ROOT / "configs/quickstart.toml"), *sets, "--dry-run"]) == 0
    assert "up to date" in capsys.readouterr().out  # without --overwrite: as before
    argv = ["sweep", str(ROOT / "configs/quickstart.toml"), *sets, "--dry-run", "--overwrite"]
    assert cli.main(argv) == 0
    printed = capsys.readouterr().out
    assert "up to date" not in printed and "--overwrite would recompute it" in printed


@pytest.mark.parametrize(
    "verb",
    [
        ["sweep", "QUICK", "-q", "--set", "sweep.vbar=[0.5]", "--set", "sweep.ic.num=2", "-o"],
        ["theory", "QUICK", "-q", "--set", "sweep.vbar=[0.5]", "-o"],
        ["plot", "CUBE", "-o"],
        ["figure", "fig3", "-o"],
        ["reproduce", "--quick", "-q", "-o"],
        ["states", "QUICK", "--vbar", "0.5", "--starts", "2", "-o"],
    ],
)
def test_output_under_a_file_is_one_line(cube_path, tmp_path, capsys, verb):
    """``-o FILE/x`` (a path below a regular file) was a FileExistsError or
    NotADirectoryError traceback: main() caught only a few OSError kinds. states must refuse
    it before its work (its table is not printed)."""
    blocker = tmp_path / "afile"
    blocker.write_text("keep")
    subst = {"QUICK": str(ROOT / "configs/quickstart.toml"), "CUBE": str(cube_path)}
    argv = [subst.get(a, a) for a in verb] + [str(blocker / "x.png")]
    assert cli.main(argv) == 2
    io = _one_line(capsys, "afile")
    assert io.out == "" and blocker.read_text() == "keep"


def test_a_fully_resumed_sweep_reports_no_engine_rate(tmp_path, capsys):
    """The summary's leg-steps/s counted the resumed chunks' runs as computed in this
    process: a sweep whose chunks were all on disk reported e.g. 2e+09 leg-steps/s (above
    the engine's rate) for no computation at all."""
    out = tmp_path / "o.nc"
    sets = ["sweep.vbar=[0.5, 0.9]", "sweep.ic.num=2", "run.chunk_size=2"]
    argv = ["sweep", str(ROOT / "configs/quickstart.toml"), "-q", "-o", str(out)]
    argv += [a for s in sets for a in ("--set", s)]
    assert cli.main([*argv, "--keep-chunks"]) == 0
    assert "leg-steps/s" in capsys.readouterr().out  # computed here: the rate is shown
    out.unlink()  # the cube lost, its 2 chunk files kept: the rerun computes nothing
    assert cli.main(argv) == 0
    printed = capsys.readouterr().out
    assert printed.startswith(f"wrote {out}: 4 runs") and "leg-steps/s" not in printed
