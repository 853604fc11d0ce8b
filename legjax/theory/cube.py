"""Theoretical density cubes: ``legjax theory CONFIG`` (method = "theory").

The same config as a sweep gives the same dims and names (``density(start, alpha, vbar,
phi)``), so panels B2/C2 of Figs. 4-6 come from the configs of B1/C1 and ``legjax compare``
holds them side by side. Initial positions are uniform on [IPEP, IAEP] (the limit of the
sweep's equally spaced grid); atoms of p(phi*) are binned into the bin holding them.
"""

from __future__ import annotations

import datetime
import time
from collections.abc import Callable

import numpy as np
import xarray as xr

from legjax import theory
from legjax.config import Config, ConfigError
from legjax.cube import reduce


def run_theory(cfg: Config, progress: Callable[[int, int], None] | None = None, *,
               arithmetic: str = "guarded") -> xr.Dataset:  # fmt: skip
    """Theoretical p(phi*) for every (start, alpha, vbar) of ``cfg`` (``theory.density``).

    Every branch is decided as exact arithmetic on the config's floats decides it (guarded
    floats, a slice recomputed in rationals when a comparison is too close to call: variable
    ``exact_fallback``); ``arithmetic="float"`` is the plain tolerance-based float walk
    (faster, its branches can differ from the exact ones: attribute ``arithmetic``).
    """
    if cfg.network is not None:  # the return maps follow one sender and one receiver
        raise ConfigError(
            f'legjax theory handles the pair preset only, not network.preset = "{cfg.preset}": '
            "the paper's return maps are those of one one-way coupled pair"
        )
    shape = (len(cfg.starts), len(cfg.alpha), len(cfg.vbar))
    nphi = len(reduce.bin_centres(cfg.bin_width))
    dens = np.zeros((*shape, nphi))
    names = ("atom_mass", "undefined_mass", "max_iterations", "pieces", "unconverged_mass")
    extra = {k: np.zeros(shape) for k in names}
    fallback = np.zeros(shape, bool)
    too_costly = np.zeros(shape, bool)
    geom = dict(iaep=cfg.iaep, ipep=cfg.ipep, c=cfg.c, vp=cfg.vp)
    t0, done, total = time.perf_counter(), 0, int(np.prod(shape))
    for i, start in enumerate(cfg.starts):
        for j, a in enumerate(cfg.alpha):
            for k, v in enumerate(cfg.vbar):
                asym = theory.asymptotic(cfg.mechanism, float(v), float(a), start,
                                         arithmetic=arithmetic, **geom)  # fmt: skip
                fallback[i, j, k] = asym.arithmetic == "exact fallback"
                too_costly[i, j, k] = asym.arithmetic == "float (exact too costly)"
                d = asym.density()
                dens[i, j, k] = d.binned(cfg.bin_width)
                extra["atom_mass"][i, j, k] = d.atoms[:, 1].sum()
                extra["undefined_mass"][i, j, k] = d.undefined
                fin = [p.l for p in asym.pieces if p.status == "finite"]
                extra["max_iterations"][i, j, k] = max(fin) if fin else -1
                extra["pieces"][i, j, k] = len(asym.pieces)
                extra["unconverged_mass"][i, j, k] = sum(
                    float(p.hi - p.lo) for p in asym.pieces if p.status in ("none", "periodic")
                ) / float(asym.geometry.D)
                done += 1
                if progress is not None:
                    progress(done, total)
    ds = _cube(cfg, dens, extra, time.perf_counter() - t0)
    ds["exact_fallback"] = (("start", "alpha", "vbar"), fallback,
                            {"long_name": "slice recomputed in rationals (a float comparison "
                             "too close to call)"})  # fmt: skip
    ds["float_only"] = (("start", "alpha", "vbar"), too_costly,
                        {"long_name": "slice computed by the plain float walk: too costly to "
                         "decide exactly (theory.PrecisionWarning)"})  # fmt: skip
    ds.attrs["arithmetic"] = {
        "guarded": "guarded floats, exact (Fraction) fallback: every branch as exact arithmetic",
        "float": "plain floats, tolerance-based: branches may differ from exact arithmetic",
    }[arithmetic]
    return ds


def _cube(cfg: Config, dens: np.ndarray, extra: dict, wall: float) -> xr.Dataset:
    from legjax._version import __version__

    dims = ("start", "alpha", "vbar")
    edges = reduce.bin_edges(cfg.bin_width)
    long = {
        "atom_mass": "mass of p(phi*) in point masses (pieces with constant phi*)",
        "undefined_mass": "fraction of start positions whose phi* is undefined",
        "max_iterations": "max over start positions of l with Sigma^(l+1) = Sigma^l (-1: none)",
        "pieces": "linear pieces of Sigma*",
        "unconverged_mass": "fraction of start positions periodic or not converged",
    }
    ds = xr.Dataset(
        {
            "density": (dims + ("phi",), dens,
                        {"long_name": "theoretical asymptotic relative phase density p(phi*)",
                         "normalisation": "sum(density) * bin_width = 1 per slice (0 if none)"}),
            **{k: (dims, v.astype(int) if k in ("max_iterations", "pieces") else v,
                   {"long_name": long[k]}) for k, v in extra.items()},
            "phi_bounds": (("phi", "bound"), np.stack([edges[:-1], edges[1:]], 1)),
        },
        coords={
            "start": ("start", np.array(cfg.starts, dtype=object)),
            "alpha": ("alpha", cfg.alpha, {"long_name": f"alpha_{cfg.mechanism}"}),
            "vbar": ("vbar", cfg.vbar, {"long_name": "normalized speed -v_r/v_p"}),
            "phi": ("phi", reduce.bin_centres(cfg.bin_width),
                    {"long_name": "relative phase (bin centre)", "bounds": "phi_bounds"}),
        },
    )  # fmt: skip
    ds.attrs.update(
        {
            "title": "legjax theoretical asymptotic relative-phase density cube",
            "config": cfg.toml(),
            "config_hash": cfg.hash(),
            "network": cfg.preset,
            "mechanism": cfg.mechanism,
            "method": "theory",
            "bin_width": cfg.bin_width,
            "dtype": "float64",
            "initial_density": "uniform on [IPEP, IAEP]",
            "tolerance": theory.TOL,
            "legjax_version": __version__,
            "wall_time_s": round(wall, 3),
            "created": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        }
    )
    return ds
