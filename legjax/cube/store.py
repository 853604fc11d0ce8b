"""Resumable sweeps: a sweep directory of finished chunks beside the cube.

``<cube>.parts/`` holds ``manifest.json`` (config hash and text, number of runs, chunk size,
one status per chunk) and one ``chunk-NNNNNN.npz`` per finished chunk (the engine's per-run
results for rows ``[k * chunk_size, (k + 1) * chunk_size)``). Every file is written to a
temporary name and renamed, so a kill at any instant leaves only whole files; a chunk file is
the proof that its chunk is done, the manifest mirrors it for readers. Rerunning the same
config resumes: finished chunks are read, not recomputed, and since every run's arithmetic is
independent of the chunk it was computed in, the assembled cube equals an uninterrupted run's.
A sweep directory of another config is refused unless ``overwrite``.
"""

from __future__ import annotations

import datetime
import json
import os
import shutil
from pathlib import Path

import numpy as np

from legjax.config import Config, ConfigError
from legjax.cube.io import atomic_path

FORMAT = 1


class StoreError(ConfigError):
    """A sweep directory that does not belong to this config (reported like a config error)."""


def parts_dir(out: str | os.PathLike) -> Path:
    out = Path(out)
    return out.with_name(out.name + ".parts")


def _atomic(path: Path, write) -> None:
    """``write(tmp)`` to a temporary file renamed over ``path`` (``io.atomic_path``: whole
    files only, mode from the umask)."""
    with atomic_path(path) as tmp:
        write(tmp)


class SweepStore:
    """The chunks of one sweep of ``cfg`` written to ``out`` (a cube path).

    n_runs, chunk_size: the plan. A new directory takes them from the caller; an existing one
    keeps its own chunk size (so a resumed sweep's chunks line up with the finished ones, even
    if ``run.chunk_size`` or ``run.max_memory`` changed in between: they do not enter the hash).
    """

    def __init__(self, out, cfg: Config, n_runs: int, chunk_size: int, *, overwrite=False):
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
            self.chunk_size = int(m["chunk_size"])
            self.resumed_from = chunk_size if chunk_size != self.chunk_size else None
        else:
            self.dir.mkdir(parents=True, exist_ok=True)
            self.chunk_size, self.resumed_from = int(chunk_size), None
        self.n_runs = n_runs
        self.n_chunks = -(-n_runs // self.chunk_size)
        self._meta = {"format": FORMAT, "config_hash": self.hash, "config": cfg.toml(),
                      "n_runs": n_runs, "chunk_size": self.chunk_size,
                      "n_chunks": self.n_chunks}  # fmt: skip
        self.done_before = sorted(self.done())
        self._write_manifest()

    def bounds(self, k: int) -> tuple[int, int]:
        return k * self.chunk_size, min((k + 1) * self.chunk_size, self.n_runs)

    def path(self, k: int) -> Path:
        return self.dir / f"chunk-{k:06d}.npz"

    def done(self) -> set[int]:
        return {k for k in range(self.n_chunks) if self.path(k).is_file()}

    def write(self, k: int, results: dict[str, np.ndarray]) -> None:
        """Save chunk ``k``'s per-run results (atomically), then the manifest."""
        lo, hi = self.bounds(k)
        for name, a in results.items():
            if len(a) != hi - lo:
                raise ValueError(f"chunk {k}: {name} has {len(a)} rows, expected {hi - lo}")

        def save(tmp):
            with open(tmp, "wb") as f:
                np.savez(f, **results)

        _atomic(self.path(k), save)
        self._write_manifest()

    def read(self, k: int) -> dict[str, np.ndarray]:
        with np.load(self.path(k)) as z:
            return {name: z[name] for name in z.files}

    def assemble(self) -> dict[str, np.ndarray]:
        """Every chunk's results concatenated in run order (all chunks must be done)."""
        missing = sorted(set(range(self.n_chunks)) - self.done())
        if missing:
            raise StoreError(f"{self.dir}: chunks {missing[:5]} not done yet")
        parts = [self.read(k) for k in range(self.n_chunks)]
        return {name: np.concatenate([p[name] for p in parts]) for name in parts[0]}

    def remove(self) -> None:
        shutil.rmtree(self.dir, ignore_errors=True)

    def _write_manifest(self) -> None:
        done = self.done()
        status = {str(k): ("done" if k in done else "pending") for k in range(self.n_chunks)}
        now = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
        text = json.dumps({**self._meta, "updated": now, "chunks": status}, indent=1)
        _atomic(self.dir / "manifest.json", lambda tmp: Path(tmp).write_text(text))
