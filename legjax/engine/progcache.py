"""Compiled programs kept on disk between processes, so a new process does not recompile.

Every ``legjax sweep`` is a fresh process, and XLA compiles each engine's program anew in
it: 1-2 s of CPU (the exact engine's queue is ~130 fusions), which is most of a small
sweep's wall time and 40 % of the dense exact sweep's (``docs/performance.md``). JAX's own
persistent cache is configured process-wide (``jax_compilation_cache_dir``), and legjax
changes no global JAX setting; so legjax keeps its own, for its own programs only.

``CachedJit(jitted)`` calls like ``jitted``. The first call with a new argument signature
(tree structure, shapes, dtypes, shardings, and the thread's ``jax_enable_x64``) lowers the
program and looks its executable up on disk under a key that names everything the compiled
code depends on: the lowered StableHLO text, the jax and jaxlib versions, the backend and
its devices, the host CPU (an executable compiled for AVX-512 must not load on a machine
without it) and the compile options. A hit deserialises it (~0.07 s); a miss compiles and
stores it. A missing, unreadable or stale entry is compiled again: the cache can cost time,
never a result.

Where: ``LEGJAX_PROGRAM_CACHE`` (a directory; ``0``, ``off`` or empty: no disk cache), else
``$XDG_CACHE_HOME/legjax/programs`` (``~/.cache/legjax/programs``). Entries are ~1 MB;
the least recently used go once the directory passes ``MAX_BYTES``.
"""

from __future__ import annotations

import hashlib
import os
import pickle
import platform
import tempfile
import threading
from pathlib import Path

import jax
import jaxlib

MAX_BYTES = 256 * 2**20  # disk cache size kept after each store (least recently used go)
SUFFIX = ".xla"
_OFF = ("", "0", "off", "no", "false")


def cache_dir() -> Path | None:
    """The disk cache directory now in force, or None when it is turned off."""
    env = os.environ.get("LEGJAX_PROGRAM_CACHE")
    if env is not None:
        return None if env.strip().lower() in _OFF else Path(env).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "legjax" / "programs"


def _host() -> str:
    """What the host's compiled code depends on: the machine and its CPU's feature flags."""
    flags = ""
    try:
        with open("/proc/cpuinfo") as f:
            flags = next((ln for ln in f if ln.startswith(("flags", "Features"))), "")
    except OSError:
        pass
    return f"{platform.machine()} {platform.processor()} {flags.strip()}"


def _leaf_key(x) -> tuple:
    sharding = getattr(x, "sharding", None)
    if hasattr(x, "shape") and hasattr(x, "dtype"):
        return (tuple(x.shape), str(x.dtype), str(sharding) if sharding is not None else None)
    return (type(x).__name__,)  # a Python scalar: traced as a weakly typed scalar


def signature(args: tuple) -> tuple:
    """The in-process key of a call: tree structure, each leaf's shape, dtype and sharding,
    and this thread's ``jax_enable_x64`` (a float32 program inside the float64 scope still
    differs: its integer indices are 64-bit)."""
    leaves, tree = jax.tree.flatten(args)
    return (tree, tuple(_leaf_key(x) for x in leaves), bool(jax.config.read("jax_enable_x64")))


def disk_key(lowered: jax.stages.Lowered) -> str:
    """The disk key of a lowered program (``sha256`` hex of everything its code depends on)."""
    devices = jax.local_devices()
    backend = devices[0].client
    parts = [
        lowered.as_text(),
        jax.__version__,
        jaxlib.__version__,
        backend.platform,
        str(getattr(backend, "platform_version", "")),
        ";".join(sorted({d.device_kind for d in devices})),
        str(len(devices)),
        _host(),
    ]
    return hashlib.sha256("\x00".join(parts).encode()).hexdigest()


def _load(path: Path):
    from jax.experimental import serialize_executable as se

    with open(path, "rb") as f:
        ids, (payload, in_tree, out_tree) = pickle.load(f)
    by_id = {d.id: d for d in jax.local_devices()}
    devices = [by_id[i] for i in ids]  # the program's own: one device for a plain jit
    compiled = se.deserialize_and_load(payload, in_tree, out_tree, execution_devices=devices)
    os.utime(path)  # least recently used goes first
    return compiled


def _store(path: Path, compiled) -> None:
    from jax.experimental import serialize_executable as se

    shardings = jax.tree.leaves((compiled.input_shardings, compiled.output_shardings))
    ids = sorted({d.id for s in shardings for d in s.device_set})
    blob = pickle.dumps((ids, se.serialize(compiled)), protocol=pickle.HIGHEST_PROTOCOL)
    path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(blob)
        os.replace(tmp, path)  # atomic: a concurrent reader sees the old entry or the new
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    _evict(path.parent, MAX_BYTES)


def _evict(root: Path, max_bytes: int) -> None:
    """Delete the least recently used entries of ``root`` until they total <= max_bytes."""
    entries = []
    for p in root.glob("*" + SUFFIX):
        try:
            st = p.stat()
        except OSError:
            continue
        entries.append((st.st_mtime, st.st_size, p))
    total = sum(size for _, size, _ in entries)
    for _, size, p in sorted(entries, key=lambda e: e[0]):
        if total <= max_bytes:
            break
        p.unlink(missing_ok=True)
        total -= size


def compile_cached(lowered: jax.stages.Lowered):
    """``lowered.compile()``, through the disk cache when it is on (``cache_dir``)."""
    root = cache_dir()
    if root is None:
        return lowered.compile()
    path = root / (disk_key(lowered) + SUFFIX)
    if path.is_file():
        try:
            return _load(path)
        except Exception:  # unreadable or from another build: compile it again
            pass
    compiled = lowered.compile()
    try:
        _store(path, compiled)
    except Exception:  # a read-only or full disk costs the next process a compile only
        pass
    return compiled


class CachedJit:
    """A jitted function whose executables come from ``compile_cached``, one per argument
    ``signature`` (so it retraces exactly when ``jax.jit`` would)."""

    def __init__(self, jitted):
        self.jitted = jitted
        self._compiled: dict = {}
        self._lock = threading.Lock()  # Dask worker threads share one process's kernels

    def __call__(self, *args):
        key = signature(args)
        fn = self._compiled.get(key)
        if fn is None:
            with self._lock:
                fn = self._compiled.get(key)
                if fn is None:
                    fn = compile_cached(self.jitted.lower(*args))
                    self._compiled[key] = fn
        return fn(*args)
