"""Resumable sweeps: a sweep directory of finished chunks beside the cube.

``<cube>.parts/`` holds ``manifest.json`` (config hash and text, number of runs, chunk size,
the finished chunks as ranges) and one ``chunk-NNNNNN.npz`` per finished chunk (the engine's per-run
results for rows ``[k * chunk_size, (k + 1) * chunk_size)``). Every file is written to a
temporary name and renamed, so a kill at any instant leaves only whole files; a chunk file is
the proof that its chunk is done, the manifest mirrors it for readers. Rerunning the same
config resumes: finished chunks are read, not recomputed, and since every run's arithmetic is
independent of the chunk it was computed in, the assembled cube equals an uninterrupted run's.
A sweep directory of another config is refused unless ``overwrite``.
"""

from __future__ import annotations

import contextlib
import datetime
import fcntl
import glob
import json
import os
import re
import shutil
from pathlib import Path
from typing import Protocol

import numpy as np

from legjax.config import ConfigError
from legjax.cube.io import atomic_path

FORMAT = 2  # 2: "done" as run-length ranges of chunk indices (1: one status per chunk)


class Hashed(Protocol):
    """What a store keys its chunks by: a sweep's ``Config`` or a chart's ``ChartConfig``."""

    def hash(self) -> str: ...

    def toml(self) -> str: ...


class StoreError(ConfigError):
    """A sweep directory that does not belong to this config (reported like a config error)."""


def check_build(meta, where) -> None:
    """Refuse to resume a store whose finished chunks another build of legjax computed
    (``_version.build_id``, recorded in ``meta`` as ``legjax_build``; a store from before
    builds were recorded has none): one result file must not mix two versions' numbers."""
    from legjax._version import build_id

    theirs = meta.get("legjax_build")
    if theirs != build_id():
        made = f"build {theirs}" if theirs else "a build that did not record itself"
        raise StoreError(f"{where} holds chunks computed by another legjax ({made}; this is "
                         f"build {build_id()}): rerun with --overwrite to compute them again, "
                         "or resume with the legjax that wrote them")  # fmt: skip


class LockedError(ConfigError):
    """Another process is writing the same output (reported like a config error)."""


def parts_dir(out: str | os.PathLike) -> Path:
    out = Path(out)
    return out.with_name(out.name + ".parts")


def lock_path(out: str | os.PathLike) -> Path:
    out = Path(out)
    return out.with_name(out.name + ".lock")


@contextlib.contextmanager
def output_lock(out: str | os.PathLike):
    """Hold ``OUT.lock`` (an exclusive ``flock``) while a verb writes ``out``; a second
    process asking for it is refused at once with ``LockedError``. The kernel drops a flock
    when its holder dies, so a lock file left by a killed process blocks nothing; the file
    is removed on a normal exit. After taking the lock the path is checked to still name the
    locked file (a holder may have unlinked it in between), else the lock is taken anew.
    Folders created for the output are removed again if they stay empty."""
    path = lock_path(out)
    made = [d for d in (path.parent, *path.parent.parents) if not d.exists()]
    path.parent.mkdir(parents=True, exist_ok=True)
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise LockedError(
                f"{out} is being written by another process (lock {path} is held); wait for "
                "it to finish or use another -o"
            ) from None
        try:
            same = os.fstat(fd).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    try:
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        yield path
    finally:
        path.unlink(missing_ok=True)
        os.close(fd)
        for d in made:  # folders made for the output, if nothing was written after all
            with contextlib.suppress(OSError):
                d.rmdir()


def remove_stale_temp(out: str | os.PathLike) -> None:
    """Delete the temporary files a killed writer of ``out`` left (``.OUT.*.tmp`` beside it,
    ``.*.tmp`` in its sweep directory; folders of a zarr store's). Call only while holding
    ``output_lock(out)``: then no other process is writing them."""
    out = Path(out)
    for tmp in [*out.parent.glob(f".{glob.escape(out.name)}.*.tmp"),
                *parts_dir(out).glob(".*.tmp")]:  # fmt: skip
        if tmp.is_dir() and not tmp.is_symlink():
            shutil.rmtree(tmp, ignore_errors=True)
        else:
            tmp.unlink(missing_ok=True)


def _atomic(path: Path, write) -> None:
    """``write(tmp)`` to a temporary file renamed over ``path`` (``io.atomic_path``: whole
    files only, mode from the umask)."""
    with atomic_path(path) as tmp:
        write(tmp)


def _ranges(done: set[int]) -> list[list[int]]:
    """Sorted chunk indices as half-open ``[lo, hi)`` ranges (a compact manifest)."""
    out: list[list[int]] = []
    for k in sorted(done):
        if out and out[-1][1] == k:
            out[-1][1] = k + 1
        else:
            out.append([k, k + 1])
    return out


class SweepStore:
    """The chunks of one sweep of ``cfg`` written to ``out`` (a cube path).

    n_runs, chunk_size: the plan. A new directory takes them from the caller; an existing one
    keeps its own chunk size (so a resumed sweep's chunks line up with the finished ones, even
    if ``run.chunk_size`` or ``run.max_memory`` changed in between: they do not enter the hash).
    A new directory is created only when the first chunk is saved, so a sweep that fails or is
    stopped before that leaves nothing behind.
    """

    def __init__(self, out, cfg: Hashed, n_runs: int, chunk_size: int, *, overwrite=False):
        self.dir = parts_dir(out)
        self.hash = cfg.hash()
        manifest = self.dir / "manifest.json"
        if self.dir.exists() and overwrite:
            shutil.rmtree(self.dir)
        if manifest.is_file():
            m = json.loads(manifest.read_text())
            if m.get("config_hash") != self.hash or m.get("n_runs") != n_runs:
                theirs = str(m.get("config_hash", "?"))[:12]
                raise StoreError(
                    f"{self.dir} holds chunks of another config (hash {theirs}, "
                    f"this config {self.hash[:12]}); rerun with --overwrite to discard them, or "
                    "write to another -o"
                )
            check_build(m, self.dir)
            self.chunk_size = int(m["chunk_size"])
            self.resumed_from = chunk_size if chunk_size != self.chunk_size else None
        else:
            self.chunk_size, self.resumed_from = int(chunk_size), None
        self.n_runs = n_runs
        self.n_chunks = -(-n_runs // self.chunk_size)
        from legjax._version import __version__, build_id

        self._meta = {"format": FORMAT, "config_hash": self.hash, "config": cfg.toml(),
                      "n_runs": n_runs, "chunk_size": self.chunk_size,
                      "n_chunks": self.n_chunks, "legjax_version": __version__,
                      "legjax_build": build_id()}  # fmt: skip
        self._done = self._scan()
        self.done_before = sorted(self._done)

    def _scan(self) -> set[int]:
        """Chunk indices with a chunk file (one directory listing, not a stat per chunk)."""
        if not self.dir.is_dir():
            return set()
        found = set()
        for e in os.scandir(self.dir):
            m = re.fullmatch(r"chunk-(\d{6,})\.npz", e.name)
            if m and int(m.group(1)) < self.n_chunks:
                found.add(int(m.group(1)))
        return found

    def bounds(self, k: int) -> tuple[int, int]:
        return k * self.chunk_size, min((k + 1) * self.chunk_size, self.n_runs)

    def path(self, k: int) -> Path:
        return self.dir / f"chunk-{k:06d}.npz"

    def done(self) -> set[int]:
        return set(self._done)

    def write(self, k: int, results: dict[str, np.ndarray]) -> None:
        """Save chunk ``k``'s per-run results (atomically), then the manifest."""
        lo, hi = self.bounds(k)
        for name, a in results.items():
            if len(a) != hi - lo:
                raise ValueError(f"chunk {k}: {name} has {len(a)} rows, expected {hi - lo}")

        def save(tmp):
            with open(tmp, "wb") as f:
                np.savez(f, **results)

        self.dir.mkdir(parents=True, exist_ok=True)
        _atomic(self.path(k), save)
        self._done.add(k)
        self._write_manifest()

    def read(self, k: int) -> dict[str, np.ndarray]:
        with np.load(self.path(k)) as z:
            return {name: z[name] for name in z.files}

    def check_complete(self) -> None:
        missing = sorted(set(range(self.n_chunks)) - self._done)
        if missing:
            raise StoreError(f"{self.dir}: chunks {missing[:5]} not done yet")

    def assemble(self) -> dict[str, np.ndarray]:
        """Every chunk's results concatenated in run order (all chunks must be done; the
        whole sweep in memory: the CLI streams instead, ``io.write_store_cube``)."""
        self.check_complete()
        parts = [self.read(k) for k in range(self.n_chunks)]
        return {name: np.concatenate([p[name] for p in parts]) for name in parts[0]}

    def remove(self) -> None:
        shutil.rmtree(self.dir, ignore_errors=True)

    def _write_manifest(self) -> None:
        now = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
        text = json.dumps({**self._meta, "updated": now, "done": _ranges(self._done)}, indent=1)
        _atomic(self.dir / "manifest.json", lambda tmp: Path(tmp).write_text(text))
