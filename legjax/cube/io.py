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

import contextlib
import datetime
import os
import platform
import secrets
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import xarray as xr

from legjax.cube import cf, reduce

ENGINE = "h5netcdf"


def make_cube(cfg, results: dict[str, np.ndarray], shape: tuple[int, ...], extra_attrs=None):
    """Label flat per-run ``results`` (from ``simulate.run_chunks``) as a cube.

    results: RunResult fields with a leading run axis in C order over ``shape`` =
        (start, alpha, vbar, ic) for a pair, (alpha, vbar, ic) for a network; per phased-leg
        fields have a trailing axis (length 1 for a pair, one per phased leg for a network).
    """
    net = cfg.network
    if net is None:  # per-run and per-leg variables share (start, alpha, vbar, ic)
        run_dims, slice_dims = ("start", "alpha", "vbar", "ic"), ("start", "alpha", "vbar")
        pdims = run_dims
    else:
        run_dims, slice_dims = ("alpha", "vbar", "ic"), ("alpha", "vbar", "leg")
        pdims = (*run_dims, "leg")
        phased = net.phased

    def per_leg(name):
        a = results[name]
        if net is None:  # a pair has one phased leg
            return (a[:, 0] if a.ndim == 2 else a).reshape(shape)
        return a.reshape(*shape, a.shape[-1])

    phase, cycles = per_leg("phase"), per_leg("cycles")
    chatter = results["chatter"].reshape(shape)  # one count per run, any leg
    finite = np.isfinite(results["x"]).all(axis=1).reshape(shape)
    bcast = (lambda a: a) if net is None else (lambda a: a[..., None])
    status = reduce.status(cycles, bcast(chatter), bcast(finite))
    phase = np.where(status == reduce.NON_FINITE, np.nan, phase)
    # density bins over ic: put it last
    by_ic = phase if net is None else np.moveaxis(phase, 2, -1)
    dens, binned = reduce.density(by_ic, cfg.bin_width)
    edges = reduce.bin_edges(cfg.bin_width)
    flags = " ".join(reduce.STATUS)
    rel = "L2 to L1" if net is None else f"each leg to {net.reference}"
    data = {
        "phase": (
            pdims,
            phase,
            {
                "long_name": f"circular mean relative phase of {rel}",
                "units": "cycle",
                "valid_range": [0.0, 1.0],
            },
        ),
        "resultant": (pdims, per_leg("resultant"), {"long_name": "mean resultant length"}),
        "cycles": (pdims, cycles, {"long_name": "reference cycles with phase defined"}),
        "undefined": (
            pdims,
            per_leg("undefined"),
            {"long_name": "reference cycles with 0 or >= 2 onsets of the leg"},
        ),
        "chatter": (
            run_dims,
            chatter,
            {"long_name": "onsets with PEP above AEP in the window (any leg)"},
        ),
        "status": (
            pdims,
            status,
            {"flag_values": np.arange(len(reduce.STATUS), dtype="i1"), "flag_meanings": flags},
        ),
        "density": (
            (*slice_dims, "phi"),
            dens,
            {
                "long_name": "asymptotic relative phase density p(phi*)",
                "normalisation": "sum(density) * bin_width = 1 per slice",
            },
        ),
        "binned": (
            slice_dims,
            binned,
            {"long_name": "runs with a defined phase, binned into density"},
        ),
        "phi_bounds": (("phi", "bound"), np.stack([edges[:-1], edges[1:]], 1)),
    }
    coords = {
        "alpha": ("alpha", cfg.alpha, {"long_name": f"alpha_{cfg.mechanism}"}),
        "vbar": ("vbar", cfg.vbar, {"long_name": "normalized speed -v_r/v_p"}),
        "phi": (
            "phi",
            reduce.bin_centres(cfg.bin_width),
            {"long_name": "relative phase (bin centre)", "bounds": "phi_bounds"},
        ),
    }
    attrs = {"network": cfg.preset}
    if net is None:
        attrs["seed"] = -1  # no random draws: equally spaced x0 (networks: sweep.ic.seed)
        coords["start"] = ("start", np.array(cfg.starts, dtype=object))
        coords["ic"] = ("ic", np.arange(len(cfg.x0)))
        coords["x0"] = ("ic", cfg.x0, {"long_name": "initial position of L2"})
        attrs["mechanism"] = cfg.mechanism
    else:
        x0, prot0 = net.initial_states(cfg.ipep, cfg.iaep)
        groups = ", ".join(net.scaled)
        coords["alpha"] = (
            "alpha",
            cfg.alpha,
            {"long_name": f"scale factor of coupling group(s) {groups}"},
        )
        coords["ic"] = ("ic", np.arange(net.n_ic))
        coords["leg"] = (
            "leg",
            np.array(phased, dtype=object),
            {"long_name": f"phased leg (phase relative to {net.reference})"},
        )
        # x0 / v0 share the phased legs' dim (so .sel(leg=...) works on every leg variable);
        # the reference leg's initial state sits beside them.
        sign = np.where(prot0, 1, -1).astype("i1")
        v_attrs = {
            "long_name": "initial velocity: +1 protraction (v_p), -1 retraction (v_r = -vbar v_p)",
            "flag_values": np.array([-1, 1], "i1"),
            "flag_meanings": "retraction protraction",
        }
        idx = [net.legs.index(leg) for leg in phased]
        data["x0"] = (("ic", "leg"), x0[:, idx], {"long_name": "initial position"})
        data["v0"] = (("ic", "leg"), sign[:, idx], v_attrs)
        data["x0_reference"] = (
            "ic",
            x0[:, net.ref],
            {"long_name": f"initial position of {net.reference}"},
        )
        data["v0_reference"] = ("ic", sign[:, net.ref], v_attrs)
        tol, least = cfg.cluster_tol, cfg.cluster_min_size
        how = (
            f"single-linkage clusters of per-run mean phases, linked within {tol:g} cycles "
            f"on the circle; clusters of fewer than {least} runs not counted"
        )
        data["clusters"] = (
            ("alpha", "vbar"),
            reduce.clusters(phase, tol, least),
            {
                "long_name": "distinct asymptotic phase states (all phased legs "
                "jointly, max norm on the torus)",
                "method": how,
            },
        )
        data["clusters_leg"] = (
            ("alpha", "vbar", "leg"),
            reduce.clusters(np.moveaxis(phase, 2, -1)[..., None], tol, least),
            {"long_name": "distinct asymptotic phases of each leg", "method": how},
        )
        import tomli_w

        attrs.update(
            {
                "reference_leg": net.reference,
                "network_toml": tomli_w.dumps({"network": net.data()}),
                "seed": net.seed,
                "scaled_groups": groups,
            }
        )
    ds = xr.Dataset(data, coords=coords)
    import jax

    from legjax._version import __version__

    dev = jax.local_devices()
    ds.attrs.update(
        {
            "title": "legjax asymptotic relative-phase density cube",
            "config": cfg.toml(),
            "config_hash": cfg.hash(),
            **attrs,
            "method": cfg.method,
            "dt": cfg.dt,
            "transient": cfg.transient,
            "window": cfg.window,
            "bin_width": cfg.bin_width,
            "dtype": cfg.dtype,
            "time_units": "config units (v_p = 1 by default, so v_r = -vbar)",
            "legjax_version": __version__,
            "jax_version": jax.__version__,
            "jaxlib_version": getattr(jax.lib, "__version__", jax.__version__),
            "numpy_version": np.__version__,
            "xarray_version": xr.__version__,
            "python_version": platform.python_version(),
            "platform": platform.platform(terse=True),
            "backend": jax.default_backend(),
            "device_kind": dev[0].device_kind,
            "device_count": len(dev),
            "created": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
            **(extra_attrs or {}),
        }
    )
    return ds


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """A fresh temporary path beside ``path`` to write to; renamed over ``path`` when the
    block completes, deleted when it raises (any exception, KeyboardInterrupt included), so
    a reader or a kill never sees a partial file. The one place legjax creates result files
    (cubes, charts, chunk files, manifests).

    The file is created with ``open(..., 0o666)`` and so honours the umask (0644 under umask
    022, like any file the user writes), not ``mkstemp``'s 0600: results stay readable by
    whoever may read the folder. ``O_EXCL`` on a random name keeps concurrent writers apart.
    """
    path = Path(path)
    while True:
        tmp = path.parent / f".{path.name}.{secrets.token_hex(4)}.tmp"
        try:
            os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
            break
        except FileExistsError:  # pragma: no cover  (a 32-bit name collision)
            continue
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_cube(ds: xr.Dataset, path: str | os.PathLike, *, argv: list[str] | None = None) -> Path:
    """Write ``ds`` to ``path`` atomically (``atomic_path``: a temporary file in the same
    directory, renamed over ``path`` only once complete, so an interrupted write never leaves a
    partial cube; the file honours the umask).

    The file gets the CF-1.11 metadata of ``legjax.cube.cf`` and a ``history`` line naming
    ``argv`` (default ``sys.argv``: the command that made it)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    ds = cf.annotate(ds, argv)
    with atomic_path(path) as tmp:
        ds.to_netcdf(tmp, engine=ENGINE, invalid_netcdf=False, encoding=cf.encoding(ds))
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
