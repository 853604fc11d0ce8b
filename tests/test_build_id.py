"""``legjax._version.build_id`` (recorded by every store and cube) on a source tree that an
editor is working in. The reference: the same function on a copy of the package module in a
folder of its own, before and after the editor's files appear."""

import importlib.util
import os
import shutil

from legjax import _version


def _build(pkg) -> str:
    spec = importlib.util.spec_from_file_location("v_copy", pkg / "_version.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)  # a fresh module: a fresh cache
    return mod.build_id()


def test_an_editor_lock_link_neither_crashes_nor_moves_the_build(tmp_path):
    """Bug caught: Emacs marks a modified buffer with a dangling symlink ``.#NAME.py`` beside
    the file; ``build_id`` read it as a source and raised FileNotFoundError, so every sweep,
    chart and cube write of an editable install failed while a file was being edited. A
    link that names no file is no source: the build is the one without it."""
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    shutil.copy(_version.__file__, pkg / "_version.py")
    (pkg / "sub" / "a.py").write_text("x = 1\n")
    before = _build(pkg)
    os.symlink("user@host.1234:1700000000", pkg / "sub" / ".#a.py")
    assert _build(pkg) == before


def test_presentation_layers_do_not_move_the_build(tmp_path):
    """An edit of a figure or of the CLI changes no number (the layers contract keeps plot,
    reproduce and cli out of every computing layer), so it must not make a resumed sweep
    refuse its chunks or reproduce recompute hours of M3 chart; an edit of a computing
    layer must move the build (bug caught: either direction)."""
    pkg = tmp_path / "pkg"
    for d in ("plot", "theory"):
        (pkg / d).mkdir(parents=True)
    shutil.copy(_version.__file__, pkg / "_version.py")
    for name in ("plot/a.py", "theory/b.py", "cli.py", "reproduce.py"):
        (pkg / name).write_text("x = 1\n")
    before = _build(pkg)
    for name in ("plot/a.py", "cli.py", "reproduce.py"):
        (pkg / name).write_text("x = 2\n")
    assert _build(pkg) == before
    (pkg / "theory" / "b.py").write_text("x = 2\n")
    assert _build(pkg) != before
