"""The package version, in one place (importable without importing legjax's layers)."""

import functools

__version__ = "0.1.0"

# Layers that present results and never compute one: the import-layer contract
# (pyproject.toml) keeps them out of every layer below, so an edit there (a figure, a CLI
# message) changes no number and leaves ``build_id`` alone.
PRESENTATION = ("plot", "reproduce.py", "cli.py", "__main__.py")


@functools.cache
def build_id() -> str:
    """sha256 (16 hex digits) of this installation's computing sources (every ``.py`` file of
    the package by relative path, except the ``PRESENTATION`` layers): the identity of the
    code that computes a result. Stores of finished chunks and chart rows record it and
    refuse to resume under another build, so that one file never mixes the results of two
    versions of the code (``__version__`` alone does not move with every change)."""
    import hashlib
    from pathlib import Path

    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        if path.relative_to(root).parts[0] in PRESENTATION:
            continue
        try:
            data = path.read_bytes()
        except OSError:  # no source: an editor's lock link (.#cli.py), a file just deleted
            continue
        h.update(path.relative_to(root).as_posix().encode() + b"\0")
        h.update(data + b"\0")
    return h.hexdigest()[:16]
