"""Density cubes as labelled xarray Datasets, written atomically as NetCDF4 (h5netcdf).

Schema (``docs/cube.md``), shared with later network cubes, which add a ``leg`` dim:

- coords ``start`` ("retraction", "protraction"), ``alpha``, ``vbar``, ``ic`` with ``x0(ic)``,
  ``phi`` (bin centres) with ``phi_bounds(phi, bound)``;
- per run ``phase``, ``resultant``, ``cycles``, ``undefined``, ``chatter``, ``status``
  over ``(start, alpha, vbar, ic)``;
- ``density(start, alpha, vbar, phi)`` with ``sum * bin_width = 1`` per slice, and
  ``binned(start, alpha, vbar)``, the runs that entered it;
- attributes: the resolved config as TOML and its hash, mechanism, method, dt, dtype,
  versions, backend and device, creation time.
"""

from __future__ import annotations

import datetime
import os
import tempfile
from pathlib import Path

import numpy as np
import xarray as xr

from legjax import reduce

ENGINE = "h5netcdf"


def make_cube(cfg, results: dict[str, np.ndarray], shape: tuple[int, ...], extra_attrs=None):
    """Label flat per-run ``results`` (from ``simulate.run_chunks``) of a pair sweep.

    results: RunResult fields with a leading run axis in C order over ``shape`` =
        (start, alpha, vbar, ic); per phased-leg fields have a trailing axis of length 1.
    """
    dims = ("start", "alpha", "vbar", "ic")

    def grid(name):
        a = results[name]  # per phased-leg fields are (runs, 1) for a pair
        return (a[:, 0] if a.ndim == 2 else a).reshape(shape)

    phase, cycles = grid("phase"), grid("cycles")
    finite = np.isfinite(results["x"]).all(axis=1).reshape(shape)
    status = reduce.status(cycles, grid("chatter"), finite)
    phase = np.where(status == reduce.NON_FINITE, np.nan, phase)
    dens, binned = reduce.density(phase, cfg.bin_width)
    edges = reduce.bin_edges(cfg.bin_width)
    flags = " ".join(reduce.STATUS)
    ds = xr.Dataset(
        {
            "phase": (dims, phase, {"long_name": "circular mean relative phase of L2 to L1",
                                    "units": "cycle", "valid_range": [0.0, 1.0]}),
            "resultant": (dims, grid("resultant"), {"long_name": "mean resultant length"}),
            "cycles": (dims, cycles, {"long_name": "reference cycles with phase defined"}),
            "undefined": (dims, grid("undefined"),
                          {"long_name": "reference cycles with 0 or >= 2 onsets of L2"}),
            "chatter": (dims, grid("chatter"),
                        {"long_name": "onsets with PEP above AEP in the window"}),
            "status": (dims, status, {"flag_values": np.arange(len(reduce.STATUS), dtype="i1"),
                                      "flag_meanings": flags}),
            "density": (("start", "alpha", "vbar", "phi"), dens,
                        {"long_name": "asymptotic relative phase density p(phi*)",
                         "normalisation": "sum(density) * bin_width = 1 per slice"}),
            "binned": (("start", "alpha", "vbar"), binned,
                       {"long_name": "runs with a defined phase, binned into density"}),
            "phi_bounds": (("phi", "bound"), np.stack([edges[:-1], edges[1:]], 1)),
        },
        coords={
            "start": ("start", np.array(cfg.starts, dtype=object)),
            "alpha": ("alpha", cfg.alpha, {"long_name": f"alpha_{cfg.mechanism}"}),
            "vbar": ("vbar", cfg.vbar, {"long_name": "normalized speed -v_r/v_p"}),
            "ic": ("ic", np.arange(len(cfg.x0))),
            "x0": ("ic", cfg.x0, {"long_name": "initial position of L2"}),
            "phi": ("phi", reduce.bin_centres(cfg.bin_width),
                    {"long_name": "relative phase (bin centre)", "bounds": "phi_bounds"}),
        },
    )  # fmt: skip
    import jax

    import legjax

    dev = jax.local_devices()
    ds.attrs.update(
        {
            "title": "legjax asymptotic relative-phase density cube",
            "config": cfg.toml(),
            "config_hash": cfg.hash(),
            "network": cfg.preset,
            "mechanism": cfg.mechanism,
            "method": cfg.method,
            "dt": cfg.dt,
            "transient": cfg.transient,
            "window": cfg.window,
            "bin_width": cfg.bin_width,
            "dtype": cfg.dtype,
            "time_units": "config units (v_p = 1 by default, so v_r = -vbar)",
            "legjax_version": legjax.__version__,
            "jax_version": jax.__version__,
            "backend": jax.default_backend(),
            "device_kind": dev[0].device_kind,
            "device_count": len(dev),
            "created": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
            **(extra_attrs or {}),
        }
    )
    return ds


def write_cube(ds: xr.Dataset, path: str | os.PathLike) -> Path:
    """Write ``ds`` to ``path`` atomically: a temporary file in the same directory, renamed
    over ``path`` only once complete, so an interrupted write never leaves a partial cube."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        ds.to_netcdf(tmp, engine=ENGINE, invalid_netcdf=False)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


class CubeError(ValueError):
    """A file that cannot be read as a legjax cube."""


def open_cube(path: str | os.PathLike) -> xr.Dataset:
    """Open a cube (or any legjax NetCDF file) as an ``xarray.Dataset``, loaded into memory
    so the file is not held open."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no such cube: {path}")
    try:
        with xr.open_dataset(path, engine=ENGINE) as ds:
            return ds.load()
    except (OSError, ValueError) as e:
        raise CubeError(f"{path} is not a readable NetCDF4 cube ({type(e).__name__}: {e})") from e
