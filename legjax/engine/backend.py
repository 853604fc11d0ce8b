"""legjax's JAX settings, scoped to legjax's own calls: importing legjax changes no global state.

- ``float64``: a decorator that runs a function with ``jax_enable_x64`` on *in the calling
  thread only* (``jax.enable_x64`` is a thread-local context manager), so float64 is legjax's
  default without flipping the user's process. Entry points that compute (a chunk, a sweep,
  a diagnostic) wear it and return numpy arrays: a float64 jax array used outside the scope
  would be truncated to float32 by the user's next operation. The scope is thread-local, so a
  Dask worker thread enters it itself (``simulate.run_chunk`` is the one place every chunk,
  local or remote, is computed). ``integrate.dtype = "float32"`` stays float32 inside it:
  every array legjax builds has an explicit dtype. The jax building blocks (``model.step``,
  ``simulate.run_one`` / ``run_batch``, ``exact.one_cycle`` / ``run_one``), composed inside
  other traced code, follow the caller's setting: call them under ``jax.enable_x64(True)``
  for float64.
- ``use_cpu_devices``: one XLA host device per core, so a sweep shards its runs over every
  core. A process-wide setting, so only the ``legjax`` command calls it (``cli.main``); in a
  notebook call it yourself right after ``import legjax``, before any JAX computation.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable
from typing import TypeVar

import jax

from legjax.config import ConfigError

F = TypeVar("F", bound=Callable)


def float64(fn: F) -> F:
    """``fn`` run with ``jax_enable_x64`` on in the calling thread, restored afterwards."""

    @functools.wraps(fn)
    def scoped(*args, **kwargs):
        with jax.enable_x64(True):
            return fn(*args, **kwargs)

    return scoped  # type: ignore[return-value]


def use_cpu_devices(n: int | None = None) -> int:
    """Ask XLA for ``n`` CPU host devices (default: ``LEGJAX_CPU_DEVICES``, else one per core)
    and return the count asked for; 0 when nothing was changed.

    Nothing is changed when the count is 1, when ``XLA_FLAGS`` already sets one
    (``--xla_force_host_platform_device_count``: the user's choice wins) or when JAX's
    backend is already running (the count can only be set before the first computation).
    """
    if n is None:
        env = os.environ.get("LEGJAX_CPU_DEVICES", "").strip()
        if env and not (env.isdigit() and int(env) >= 1):
            raise ConfigError(f"LEGJAX_CPU_DEVICES must be a positive integer, not {env!r}")
        n = int(env) if env else os.cpu_count() or 1
    if n <= 1 or "host_platform_device_count" in os.environ.get("XLA_FLAGS", ""):
        return 0
    try:
        jax.config.update("jax_num_cpu_devices", n)
    except RuntimeError:  # backend already initialised: keep its devices
        return 0
    return n
