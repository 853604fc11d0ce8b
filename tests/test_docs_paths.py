"""Every module path and dotted name the README, docs/ and the notebook show resolves.

The bug it catches: a doc or notebook that still names a module or function after it moved
(the layout change of CHANGELOG.md), which a reader would copy and get an ImportError.
Expected values come from Python's import system itself, not from legjax."""

import importlib
import json
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOTTED = re.compile(r"\blegjax(?:\.[A-Za-z_][A-Za-z0-9_]*)+")
FROM = re.compile(r"^\s*from (legjax[\w.]*) import ([\w, ]+)", re.M)
NOT_PYTHON = {"legjax.toml", "legjax.nc", "legjax.zarr"}  # file names in prose


def _texts() -> dict[str, str]:
    docs = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    out = {str(p.relative_to(ROOT)): p.read_text() for p in docs}
    for nb in sorted((ROOT / "experiments").glob("*.ipynb")):
        cells = json.loads(nb.read_text())["cells"]
        out[str(nb.relative_to(ROOT))] = "\n".join("".join(c["source"]) for c in cells)
    return out


def _resolve(dotted: str) -> object:
    parts = dotted.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ModuleNotFoundError:
            continue
        for name in parts[i:]:
            obj = getattr(obj, name)
        return obj
    raise ModuleNotFoundError(dotted)


def _names() -> list[tuple[str, str]]:
    seen = set()
    for where, text in _texts().items():
        for m in FROM.finditer(text):
            seen |= {(where, f"{m.group(1)}.{n.split(' as ')[0].strip()}")
                     for n in m.group(2).split(",") if n.strip()}  # fmt: skip
        seen |= {(where, d.rstrip(".")) for d in DOTTED.findall(text) if d not in NOT_PYTHON}
    return sorted(seen)


def test_the_docs_show_module_paths():
    """Guards the test below against passing vacuously (a regex that finds nothing)."""
    names = {n for _, n in _names()}
    shown = {"legjax.theory", "legjax.open_cube", "legjax.cube.compare", "legjax.theory.cube"}
    assert shown <= names


@pytest.mark.parametrize(("where", "dotted"), _names())
def test_every_path_the_docs_show_resolves(where, dotted):
    _resolve(dotted)
