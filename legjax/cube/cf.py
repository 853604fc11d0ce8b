"""CF-1.11 metadata for every file legjax writes (sweep, exact, theory, network and chart cubes).

``annotate(ds)`` returns a copy with the global ``Conventions``, ``history`` and
``schema_version`` attributes, units and ``long_name`` on every variable, and ``encoding(ds)``
the per-variable NetCDF encoding: no ``_FillValue`` on coordinates and cell bounds (CF 2.5.1,
7.1) and string coordinates as fixed-width char arrays (CF 2.2; netCDF-4 variable-length strings
are not CF). xarray reads both back as before (str coordinates, NaN-filled data variables).

The model is dimensionless: lengths in units where IAEP - IPEP = D, time in units where
v_p = 1 (``docs/cube.md``), so positions, speeds and counts carry the CF unit "1"; phases are in
"cycle" (UDUNITS), densities per cycle.
"""

from __future__ import annotations

import datetime
import shlex
import sys
from pathlib import Path

import numpy as np
import xarray as xr

from legjax._version import __version__

CONVENTIONS = "CF-1.11"
SCHEMA_VERSION = 2  # 1: legjax 0.1 (no schema_version attribute); 2: CF-annotated cubes

# name -> (units, long_name if the variable has none); None units: a flag variable (CF 3.5)
_META: dict[str, tuple[str | None, str]] = {
    "vbar": ("1", "normalized speed -v_r/v_p"),
    "alpha": ("1", "coupling strength"),
    "phi": ("cycle", "relative phase (bin centre)"),
    "ic": ("1", "initial condition index"),
    "start": (None, "initial velocity family of the receiving leg (Sigma_r, Sigma_p)"),
    "leg": (None, "phased leg"),
    "region": ("1", "region index (signature)"),
    "x0": ("1", "initial position"),
    "x0_reference": ("1", "initial position of the reference leg"),
    "v0": (None, "initial velocity"),
    "v0_reference": (None, "initial velocity of the reference leg"),
    "phase": ("cycle", "circular mean relative phase"),
    "resultant": ("1", "mean resultant length"),
    "cycles": ("1", "reference cycles with phase defined"),
    "undefined": ("1", "reference cycles with 0 or >= 2 onsets of the leg"),
    "chatter": ("1", "onsets with PEP above AEP in the window"),
    "status": (None, "run status"),
    "density": ("cycle-1", "asymptotic relative phase density p(phi*)"),
    "binned": ("1", "runs with a defined phase, binned into density"),
    "clusters": ("1", "distinct asymptotic phase states"),
    "clusters_leg": ("1", "distinct asymptotic phases of each leg"),
    "atom_mass": ("1", "mass of p(phi*) in point masses"),
    "undefined_mass": ("1", "fraction of start positions whose phi* is undefined"),
    "unconverged_mass": ("1", "fraction of start positions periodic or not converged"),
    "max_iterations": ("1", "max over start positions of l with Sigma^(l+1) = Sigma^l"),
    "pieces": ("1", "linear pieces of Sigma*"),
    "iterations": ("1", "smallest n with Sigma^(n+1) = Sigma^n"),
    "pieces_first": ("1", "pieces of Sigma_r / Sigma_p"),
    "pieces_asymptotic": ("1", "pieces of Sigma_r* / Sigma_p*"),
    "multiple_stepping": (None, "some cycle of Sigma has >= 2 onsets of L2"),
    "period": ("1", "period (L1 cycles) of a periodic orbit"),
    "compression": ("1", "fraction of start positions with phi* near vbar/(vbar+1)"),
    "signature": ("1", "region: index into signatures"),
    "signatures": (None, "sequence-of-intersections signature"),
}


def history_line(argv: list[str] | None = None) -> str:
    """One CF ``history`` line: UTC time, the command that made the file, legjax's version."""
    argv = sys.argv if argv is None else argv
    prog = Path(argv[0]).name if argv and argv[0] else "python"
    if prog in ("__main__.py", "-m"):
        prog = "legjax"
    now = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    return f"{now}: {shlex.join([prog, *argv[1:]])} (legjax {__version__})"


def variable_attrs(name: str, dtype: np.dtype, attrs: dict) -> dict:
    """``attrs`` of the variable ``name`` with its CF ``long_name`` and ``units`` added."""
    units, long_name = _META.get(name, ("1", name.replace("_", " ")))
    attrs = dict(attrs)
    attrs.setdefault("long_name", long_name)
    if dtype.kind == "b":  # stored as int8 by xarray: a two-valued flag (CF 3.5)
        attrs.update(flag_values=np.array([0, 1], np.int8), flag_meanings="false true")
    if "flag_values" in attrs or dtype.kind in "OUS":
        return attrs  # flags and strings carry no units (CF 3.1, 3.5)
    if units is not None:
        attrs.setdefault("units", units)
    return attrs


def _bounds(ds: xr.Dataset) -> dict[str, str]:
    """Cell-bounds variable -> its parent coordinate (CF 7.1)."""
    return {v.attrs["bounds"]: str(k) for k, v in ds.variables.items() if "bounds" in v.attrs}


def annotate(ds: xr.Dataset, argv: list[str] | None = None) -> xr.Dataset:
    """A copy of ``ds`` with CF-1.11 global and per-variable attributes (module docstring).

    An existing ``history`` is kept and the new line prepended (CF 2.6.2: newest first)."""
    out = ds.copy()
    bounds = _bounds(out)
    for name, var in out.variables.items():
        if name not in bounds:
            var.attrs = variable_attrs(str(name), var.dtype, var.attrs)
    for name in bounds:  # CF 7.1: bounds are part of their parent's metadata, need none
        out.variables[name].attrs = {}
    old = out.attrs.get("history")
    line = history_line(argv)
    out.attrs.update(
        Conventions=CONVENTIONS,
        history=f"{line}\n{old}" if old else line,
        schema_version=SCHEMA_VERSION,
    )
    return out


def encoding(ds: xr.Dataset) -> dict[str, dict]:
    """Per-variable NetCDF encoding for ``ds`` (pass as ``to_netcdf(encoding=...)``)."""
    enc: dict[str, dict] = {}
    bounds = _bounds(ds)
    for name, var in ds.variables.items():
        e: dict = {}
        if name in ds.coords or name in bounds:
            e["_FillValue"] = None
        if var.dtype.kind in "OU":
            width = max((len(str(s).encode()) for s in np.ravel(var.values)), default=1)
            e.update(dtype="S1", char_dim_name=f"{name}_strlen{max(width, 1)}")
            e.setdefault("_FillValue", None)
        if e:
            enc[str(name)] = e
    return enc


def schema_version(ds: xr.Dataset) -> int:
    """The cube's schema version: 1 for files legjax 0.1 wrote (no attribute)."""
    return int(ds.attrs.get("schema_version", 1))
