"""Compiled programs kept on disk between processes, so a new process does not recompile.

Every ``legjax sweep`` is a fresh process, and XLA compiles each engine's program anew in
it: 1-2 s of CPU (the exact engine's queue is ~130 fusions), which is most of a small
sweep's wall time and 40 % of the dense exact sweep's (``docs/performance.md``). JAX's own
persistent cache is configured process-wide (``jax_compilation_cache_dir``), and legjax
changes no global JAX setting; so legjax keeps its own, for its own programs only.

``CachedJit(jitted)`` calls like ``jitted``. The first call with a new argument signature
(tree structure, shapes, dtypes, weak types, shardings, and the thread's JAX trace context:
x64, default device, ...) lowers the program and looks its executable up on disk under a key
that names everything the compiled code depends on: the lowered StableHLO text, the jax and
jaxlib versions, the backend and its devices, every JAX configuration value, ``XLA_FLAGS``
and ``LIBTPU_INIT_ARGS`` (compiler flags: fast math would change results), and the host CPU
(an executable compiled for AVX-512 must not load on a machine without it). A hit
deserialises it (~0.07 s); a miss compiles and stores it. A missing, unreadable or stale
entry is compiled again. Under a JAX transformation (a tracer among the arguments) or
``jax.disable_jit`` the call goes to ``jitted`` itself.

Where: ``LEGJAX_PROGRAM_CACHE`` (a directory; ``0``, ``off`` or empty: no disk cache), else
``$XDG_CACHE_HOME/legjax/programs`` (``~/.cache/legjax/programs``). Entries are unpickled,
so a directory that others may write to (not owned by the user, or group- or
world-writable) is not used. Entries are ~1 MB; the least recently used go once the
directory passes ``MAX_BYTES``.
"""

from __future__ import annotations

import contextlib
import hashlib
import logging
import os
import pickle
import platform
import tempfile
import threading
import time
from pathlib import Path

import jax
import jaxlib

log = logging.getLogger("legjax")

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
        return (tuple(x.shape), str(x.dtype), bool(getattr(x, "weak_type", False)),
                str(sharding) if sharding is not None else None)  # fmt: skip
    return (type(x).__name__,)  # a Python scalar: traced as a weakly typed scalar


def _trace_context() -> tuple:
    """What ``jax.jit`` keys its own cache on besides the arguments (x64, default device,
    ...): the thread's trace context (a float32 program inside the float64 scope still
    differs: its integer indices are 64-bit)."""
    try:
        from jax._src import config as _jax_config

        return _jax_config.trace_context()
    except (ImportError, AttributeError):  # another jax: the settings that matter here
        return (jax.config.read("jax_enable_x64"), repr(jax.config.jax_default_device))


def signature(leaves: list, tree) -> tuple:
    """The in-process key of a call (its arguments flattened: ``jax.tree.flatten``): tree
    structure, each leaf's shape, dtype, weak type and sharding, and the thread's JAX trace
    context."""
    return (tree, tuple(_leaf_key(x) for x in leaves), _trace_context())


def _config_text() -> str:
    """Every JAX configuration value (the thread's, where it has its own) and the compiler
    flags of the environment, one ``name=value`` per line."""
    lines = []
    for name in sorted(jax.config.values):
        try:
            value = getattr(jax.config, name)
        except AttributeError:
            value = "?"
        lines.append(f"{name}={value!r}")
    lines += [f"{v}={os.environ.get(v, '')}" for v in ("XLA_FLAGS", "LIBTPU_INIT_ARGS")]
    return "\n".join(lines)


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
        _config_text(),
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
    with contextlib.suppress(OSError):  # a read-only cache still serves its entries
        os.utime(path)  # least recently used goes first
    return compiled


def _store(path: Path, compiled) -> None:
    from jax.experimental import serialize_executable as se

    shardings = jax.tree.leaves((compiled.input_shardings, compiled.output_shardings))
    ids = sorted({d.id for s in shardings for d in s.device_set})
    blob = pickle.dumps((ids, se.serialize(compiled)), protocol=pickle.HIGHEST_PROTOCOL)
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
    """Delete the least recently used entries of ``root`` until they total <= max_bytes,
    and temporary files a killed writer left (older than a day)."""
    for tmp in root.glob("*.tmp"):
        with contextlib.suppress(OSError):
            if time.time() - tmp.stat().st_mtime > 86400:
                tmp.unlink()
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


_WARNED: set[Path] = set()


def _private(root: Path) -> bool:
    """Whether ``root`` (made if missing) is safe to unpickle from: a directory owned by
    this user that no one else may write to. Warns once per directory when it is not."""
    try:
        root.mkdir(parents=True, exist_ok=True, mode=0o700)
        st = root.stat()
    except OSError:
        return True  # unusable: every access fails and falls back to a compile
    ok = st.st_uid == os.getuid() and not st.st_mode & 0o022
    if not ok and root not in _WARNED:
        _WARNED.add(root)
        log.warning("program cache %s is writable by others or not yours: not used "
                    "(LEGJAX_PROGRAM_CACHE)", root)  # fmt: skip
    return ok


def compile_cached(lowered: jax.stages.Lowered):
    """``lowered.compile()``, through the disk cache when it is on (``cache_dir``)."""
    root = cache_dir()
    if root is None or not _private(root):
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
    ``signature`` (tree, avals, shardings and trace context, as ``jax.jit`` keys them)."""

    def __init__(self, jitted):
        self.jitted = jitted
        self._compiled: dict = {}
        self._lock = threading.Lock()  # Dask worker threads share one process's kernels

    def __call__(self, *args):
        leaves, tree = jax.tree.flatten(args)
        if jax.config.jax_disable_jit or any(isinstance(x, jax.core.Tracer) for x in leaves):
            return self.jitted(*args)  # under a transformation: jit composes, AOT does not
        key = signature(leaves, tree)
        fn = self._compiled.get(key)
        if fn is None:
            with self._lock:
                fn = self._compiled.get(key)
                if fn is None:
                    fn = compile_cached(self.jitted.lower(*args))
                    self._compiled[key] = fn
        return fn(*args)
