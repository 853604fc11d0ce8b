"""Every command in the README runs (issue 12, "classes, not cases"): the shell lines of
README.md's ```bash blocks, parsed here, run in order in a temporary folder holding a copy of
``configs/``, so results written by one line are read by the next, as a reader would run them.

How each command is run:
- ``legjax VERB ...`` (and ``python -m legjax ...``): ``cli.main`` in this process, parsed with
  the shell's quoting rules (``shlex``); sweeps, theory and charts get ``--set`` reductions
  appended (``REDUCE``: later ``--set``s win, so the README's own keys stay in force where mine
  do not touch them); everything else runs as written. It must exit 0.
- Skipped, and why: ``pip install ...`` (installs, nothing to check offline); ``python -m
  pytest`` (this suite itself); ``legjax reproduce`` (~30 s; has no ``--set``): its arguments
  are parsed by the real parser here and the same run is tests/test_reproduce.py).
- Any other shell syntax (pipes, redirections, ``;``) fails the test: extend the runner, or
  the README would hold a command nobody checks.

The reductions keep a multistable network slice on the grid (vbar 0.64 and 0.82 with 8 ICs
and 3 alphas), so the multi-alpha report that crashed with int(NaN) is exercised, and the
speeds the README selects with ``legjax plot --vbar`` (0.5, 0.9).
"""

import re
import shlex
import shutil
from pathlib import Path

import pytest

from legjax import cli

ROOT = Path(__file__).parent.parent
SWEEP = ["sweep.vbar=[0.5, 0.64, 0.82, 0.9]", "sweep.ic.num=8", "integrate.transient=10.0",
         "integrate.window=20.0"]  # fmt: skip
REDUCE = {
    "sweep": SWEEP,
    "theory": SWEEP,
    "chart": ["chart.vbar.num=4", "chart.alpha.num=4", "chart.nx=51", "chart.workers=1"],
}
SKIP = {"pip": "installs packages", "pytest": "the test suite itself",
        "reproduce": "covered by tests/test_reproduce.py (~30 s, no --set)"}  # fmt: skip


def readme_commands(text: str) -> list[list[str]]:
    """Every command of the README's ```bash blocks, in order: each line split into its
    ``&&``-joined commands, each command as argv (shell quoting, comments stripped)."""
    blocks = re.findall(r"^```bash\n(.*?)^```", text, flags=re.S | re.M)
    out = []
    for line in (ln for b in blocks for ln in b.splitlines()):
        lex = shlex.shlex(line, posix=True, punctuation_chars=True)
        lex.whitespace_split, lex.commenters = True, "#"
        argv: list[str] = []
        for tok in lex:
            if tok == "&&":
                out.append(argv)
                argv = []
            elif set(tok) <= set("|&;<>()"):
                raise AssertionError(f"README line uses shell syntax {tok!r}: {line}")
            else:
                argv.append(tok)
        if argv:
            out.append(argv)
    return out


def _legjax_args(argv: list[str]) -> list[str] | None:
    """The arguments after ``legjax`` / ``python -m legjax``; None for any other program."""
    if argv[0] == "legjax":
        return argv[1:]
    if argv[:3] == ["python", "-m", "legjax"]:
        return argv[3:]
    return None


def _skip_reason(argv: list[str]) -> str | None:
    if argv[:2] == ["pip", "install"]:
        return SKIP["pip"]
    if argv[:3] == ["python", "-m", "pytest"]:
        return SKIP["pytest"]
    args = _legjax_args(argv)
    if args and args[0] == "reproduce":
        cli._parser().parse_args(args)  # its options exist (a typo fails here)
        return SKIP["reproduce"]
    return None


def test_readme_parser_finds_the_commands():
    """The extraction itself, on a hand-written block: quoting, comments, ``&&``, and a pipe
    refused (so an unchecked command cannot slip through)."""
    text = "x\n```bash\na 'b c' && d # e\nf --set 'k=[1, 2]'\n```\n```python\nno\n```\n"
    assert readme_commands(text) == [["a", "b c"], ["d"], ["f", "--set", "k=[1, 2]"]]
    with pytest.raises(AssertionError, match="shell syntax"):
        readme_commands("```bash\nlegjax info x.nc | head -1\n```\n")


def test_every_readme_command_runs(tmp_path, monkeypatch, capsys):
    """Each README command exits 0 in a copy of configs/ (reduced grids for the slow verbs).
    Guards the README against rot: the c3.nc example crashed with a traceback (exit 1)."""
    shutil.copytree(ROOT / "configs", tmp_path / "configs")
    monkeypatch.chdir(tmp_path)
    commands = readme_commands((ROOT / "README.md").read_text())
    ran, skipped = [], []
    for argv in commands:
        reason = _skip_reason(argv)
        if reason:
            skipped.append((argv, reason))
            continue
        args = _legjax_args(argv)
        assert args is not None, f"README runs a program the test does not know: {argv}"
        extra = [a for s in REDUCE.get(args[0], []) for a in ("--set", s)]
        rc = cli.main([*args, *extra])
        err = capsys.readouterr().err
        assert rc == 0, f"README command failed (exit {rc}): {shlex.join(argv)}\n{err}"
        ran.append(args[0])
    # the README's main verbs are all exercised (a parse that found nothing would pass)
    assert {"sweep", "plot", "info", "theory", "compare", "figure", "chart"} <= set(ran)
    assert {r for _, r in skipped} <= set(SKIP.values())
