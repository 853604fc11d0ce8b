"""Distances between two density cubes: simulation against simulation or against theory.

Array kernels first (plain numpy, phi on the last axis, any leading axes), then the labelled
wrapper ``distances`` that aligns two cubes and returns a Dataset over their slice dims
(``slice_dims``: (start, alpha, vbar) for a pair cube, (alpha, vbar, leg) for a network cube),
then a text table and the paper-style side-by-side figure (Fig. 4 B1 | B2). Metrics and units:
``docs/compare.md``.

The circle. A cube's bins are ``[k bw, (k + 1) bw)`` for ``k = 0 .. n - 1`` and the last one
overhangs 1 when ``bw`` does not tile [0, 1) (the paper's 0.0075: n = 134, ``n bw = 1.005``;
``reduce.bin_edges``). Every metric here treats the support as the circle of circumference
``L = n bw`` with one point mass per bin at its centre, i.e. it measures distance in bins
(times ``bw``). Then a one-bin rotation is exactly one bin width, including across the seam
(first bin next to the last), as it is for the histogram itself. Wrapping the last centre mod 1
instead would place it 0.0025 from the first centre but 0.0075 from its other neighbour, so a
rotation of the histogram would not be an isometry. The price: a transport across the 0/1 seam
is charged at most ``L - 1`` (0.005 for the paper's bins, less than one bin) more per unit mass
than on the true unit circle, so W1 differs from the unit-circle value by at most ``L - 1``.
"""

from __future__ import annotations

import math
import os

import numpy as np
import xarray as xr

from legjax.cube import reduce
from legjax.cube.io import CubeError

SLICE_DIMS = ("start", "alpha", "vbar")  # a pair cube's slices
NETWORK_SLICE_DIMS = ("alpha", "vbar", "leg")  # a network cube's: no start, per phased leg
_DIGITS = 12  # coords match after rounding to this many decimals (linspace vs list round-off)

# ---------------------------------------------------------------------------------------------
# Array kernels: p, q are densities (..., n) per unit phase on n bins of width bin_width.


def _masses(p: np.ndarray, bin_width: float) -> tuple[np.ndarray, np.ndarray]:
    """Bin masses of ``p (..., n)`` normalised to 1, and ``ok (...)``: the slice has mass.

    Non-finite bins carry no mass (a cube marks a slice with nothing binned as all NaN).
    Normalising again guards against a theory density that integrates to 1 only to within
    its quadrature, which would otherwise leak into W1 (W1 needs equal total masses).
    """
    m = np.where(np.isfinite(p), np.asarray(p, float), 0.0) * bin_width
    tot = m.sum(-1)
    ok = np.isfinite(tot) & (tot > 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return m / np.where(ok, tot, 1.0)[..., None], ok


def circular_w1(p: np.ndarray, q: np.ndarray, bin_width: float) -> np.ndarray:
    """Circular Wasserstein-1 distance (in cycles) between densities ``p, q (..., n)``.

    Returns ``(...)``; NaN where either slice has no mass. Each density is a distribution of
    point masses ``density * bin_width`` at the bin centres of the circle of circumference
    ``n * bin_width`` (module docstring). The closed form on the circle (Cabrelli & Molter
    1995; Rabin, Delon & Gousseau 2011) is ``W1 = min_c integral |F - G - c| dx``, attained at
    ``c = median(F - G)`` weighted by arc length. With masses at the centres, ``F - G`` is
    constant on the n arcs between consecutive centres (including the seam arc from the last
    centre to the first, where it equals the total mass difference, 0), each of length
    ``bin_width``: the integral is ``bin_width`` times a sum over bins and the weighted median
    is a plain median.
    """
    mp, okp = _masses(p, bin_width)
    mq, okq = _masses(q, bin_width)
    d = np.cumsum(mp - mq, axis=-1)  # F - G on the arc after each bin's centre
    c = np.median(d, axis=-1, keepdims=True)  # any c between the middle two is a minimiser
    w1 = bin_width * np.abs(d - c).sum(-1)
    return np.where(okp & okq, w1, np.nan)


def l1_distance(p: np.ndarray, q: np.ndarray, bin_width: float) -> np.ndarray:
    """``integral |p - q| dphi`` in [0, 2] (2 iff disjoint supports); ``(..., n) -> (...)``."""
    mp, okp = _masses(p, bin_width)
    mq, okq = _masses(q, bin_width)
    return np.where(okp & okq, np.abs(mp - mq).sum(-1), np.nan)


def support_overlap(p: np.ndarray, q: np.ndarray, bin_width: float) -> np.ndarray:
    """Mass-weighted support overlap in [0, 1]; ``(..., n) -> (...)``.

    ``min(mass of p on supp q, mass of q on supp p)`` with ``supp`` the bins of positive
    mass: 1 iff the supports coincide, 0 iff they are disjoint. Weighting by mass (rather than
    the Jaccard index of the supports) keeps a few stray runs in otherwise empty bins from
    counting as much as the main band.
    """
    mp, okp = _masses(p, bin_width)
    mq, okq = _masses(q, bin_width)
    ov = np.minimum(np.where(mq > 0, mp, 0).sum(-1), np.where(mp > 0, mq, 0).sum(-1))
    return np.where(okp & okq, ov, np.nan)


def mode_shift(p: np.ndarray, q: np.ndarray, bin_width: float) -> np.ndarray:
    """Signed shift (cycles) of the main band, mode of ``q`` minus mode of ``p``, ``(...)``.

    The mode is the first bin of largest mass; the difference is taken on the same circle of
    ``n`` bins as W1, via ``reduce.circ_distance`` on fractions of it, so it lies in
    ``[-n bw / 2, n bw / 2)`` and is a whole number of bin widths. NaN where either has no mass.
    """
    mp, okp = _masses(p, bin_width)
    mq, okq = _masses(q, bin_width)
    n = mp.shape[-1]
    k = np.argmax(mq, axis=-1) - np.argmax(mp, axis=-1)
    shift = reduce.circ_distance(k / n, 0.0) * n * bin_width
    return np.where(okp & okq, shift, np.nan)


# ---------------------------------------------------------------------------------------------
# Labelled: cubes in, Dataset out.


def _bin_width(ds: xr.Dataset, name: str) -> float:
    if "bin_width" in ds.attrs:
        return float(ds.attrs["bin_width"])
    if "phi_bounds" in ds:
        b = ds["phi_bounds"].values
        return float(b[0, 1] - b[0, 0])
    raise CubeError(f"{name}: no bin_width attribute or phi_bounds: not a legjax cube")


def _source(ds: xr.Dataset, default: str) -> str:
    return os.fspath(ds.encoding.get("source", default))


def is_network(ds: xr.Dataset) -> bool:
    """Whether ``ds`` (a cube or a ``distances`` result) is of a network: it has a ``leg`` dim."""
    var = ds["density"] if "density" in ds else ds["w1"] if "w1" in ds else ds
    return "leg" in var.dims


def slice_dims(ds: xr.Dataset) -> tuple[str, ...]:
    """The dims a cube's densities are sliced over: ``NETWORK_SLICE_DIMS`` for a network cube
    (``leg`` in density's dims), else ``SLICE_DIMS``."""
    return NETWORK_SLICE_DIMS if is_network(ds) else SLICE_DIMS


def _check(ds: xr.Dataset, name: str) -> tuple[str, ...]:
    """Raise ``CubeError`` unless ``ds`` has a density over its slice dims and phi; return them."""
    if "density" not in ds:
        raise CubeError(f"{name} holds no density variable: not a legjax cube")
    dims = slice_dims(ds)
    missing = [d for d in (*dims, "phi") if d not in ds["density"].dims]
    if missing:
        raise CubeError(f"{name}: density lacks dims {missing}: not a legjax cube")
    return dims


def _key(v) -> object:
    return round(float(v), _DIGITS) if isinstance(v, int | float | np.number) else str(v)


def align(a: xr.Dataset, b: xr.Dataset) -> tuple[xr.Dataset, xr.Dataset]:
    """The slices of ``a`` and ``b`` at their common slice coordinates (``slice_dims``: start,
    alpha, vbar for pair cubes; alpha, vbar, leg for network cubes), in ``a``'s order.

    Coordinates match exactly after rounding to 12 decimals (legs by name); ``b``'s (and its
    phi centres, equal to 1e-12) are then relabelled with ``a``'s so the two align in xarray.
    Raises ``CubeError`` if one is a pair cube and the other a network cube, if two network
    cubes phase against different reference legs, if the phi bins differ or if some slice dim
    has no value common to both.
    """
    na, nb = _source(a, "A"), _source(b, "B")
    dims = _check(a, na)
    if _check(b, nb) != dims:
        pair, net = (na, nb) if dims == SLICE_DIMS else (nb, na)
        raise CubeError(
            f"cannot compare a pair cube with a network cube ({pair} is a pair cube, "
            f"{net} a network cube)"
        )
    ra, rb = a.attrs.get("reference_leg"), b.attrs.get("reference_leg")
    if ra is not None and rb is not None and str(ra) != str(rb):
        raise CubeError(f"{na} and {nb} phase against different reference legs ({ra} vs {rb})")
    bwa, bwb = _bin_width(a, na), _bin_width(b, nb)
    same_bins = (
        math.isclose(bwa, bwb, rel_tol=1e-12)
        and a.sizes["phi"] == b.sizes["phi"]
        and np.allclose(a["phi"].values, b["phi"].values, rtol=0, atol=1e-12)
    )
    if not same_bins:
        raise CubeError(
            f"{na} and {nb} have different phi bins "
            f"({a.sizes['phi']} of {bwa:g} vs {b.sizes['phi']} of {bwb:g})"
        )
    ia, ib = {}, {}
    for dim in dims:
        kb = {_key(v): i for i, v in enumerate(b[dim].values)}
        pairs = [(i, kb[_key(v)]) for i, v in enumerate(a[dim].values) if _key(v) in kb]
        if not pairs:
            raise CubeError(f"{na} and {nb} share no {dim} value: nothing to compare")
        ia[dim], ib[dim] = (list(t) for t in zip(*pairs, strict=True))
    a2, b2 = a.isel(ia), b.isel(ib)
    # phi too: equal to 1e-12 is not equal to xarray, whose exact join would refuse them
    return a2, b2.assign_coords({d: a2[d] for d in (*dims, "phi")})


def distances(a: xr.Dataset, b: xr.Dataset) -> xr.Dataset:
    """W1, L1, support overlap and band shift of ``b``'s densities against ``a``'s.

    Returns a Dataset with ``w1, l1, overlap, band_shift`` over the slice dims (``slice_dims``:
    (start, alpha, vbar) for pair cubes, (alpha, vbar, leg) for network cubes) at the common
    coordinates (``align``), NaN where either slice has no mass; attributes name the two
    methods and files and the bin width (and, for networks, the network and reference leg).
    See the kernels above for each metric.
    """
    a2, b2 = align(a, b)
    bw = _bin_width(a2, "A")
    pa, pb = a2["density"], b2["density"]

    def metric(fn, **attrs):
        out = xr.apply_ufunc(fn, pa, pb, kwargs={"bin_width": bw},
                             input_core_dims=[["phi"], ["phi"]], keep_attrs=False)  # fmt: skip
        return out.rename(None).assign_attrs(attrs)

    ds = xr.Dataset(
        {
            "w1": metric(circular_w1, long_name="circular Wasserstein-1 distance",
                         units="cycle"),
            "l1": metric(l1_distance, long_name="L1 distance integral |p_a - p_b| dphi",
                         units="1", valid_range=[0.0, 2.0]),
            "overlap": metric(support_overlap, units="1", valid_range=[0.0, 1.0],
                              long_name="min(mass of a on supp b, mass of b on supp a)"),
            "band_shift": metric(mode_shift, units="cycle",
                                 long_name="circular difference of modes, b minus a"),
        }
    )  # fmt: skip
    ds = ds.transpose(*slice_dims(a2), ...)
    ds.attrs.update(
        {
            "title": "legjax comparison of two density cubes",
            "method_a": str(a.attrs.get("method", "?")),
            "method_b": str(b.attrs.get("method", "?")),
            "file_a": _source(a, ""),
            "file_b": _source(b, ""),
            "bin_width": bw,
            "n_bins": a2.sizes["phi"],
            "circle": "support is the circle of circumference n_bins * bin_width (docs/compare.md)",
        }
    )
    if is_network(a2):
        for k in ("network", "reference_leg"):
            if k in a.attrs:
                ds.attrs[k] = str(a.attrs[k])
    return ds


def table(ds: xr.Dataset) -> str:
    """A text table of ``distances(...)``: one row per slice, then a summary line with the max
    and median W1 over the slices with a value.

    Pair cubes: a ``start`` column, rows sorted by start (in the cube's order), alpha, vbar.
    Network cubes: a ``leg`` column in its place, rows sorted by leg (in the cube's order, the
    phased legs against the reference leg), alpha, vbar.
    """
    cat = "leg" if is_network(ds) else "start"  # the categorical slice dim, first column
    flat = ds[["w1", "l1", "overlap", "band_shift"]].to_dataframe().reset_index()
    # start (leg) in the cube's order (retraction first, as the paper), alpha, vbar ascending
    order = {str(s): i for i, s in enumerate(ds[cat].values)}
    flat["_cat"] = flat[cat].map(lambda v: order[str(v)])
    flat = flat.sort_values(["_cat", "alpha", "vbar"], kind="stable")
    a = f"{ds.attrs.get('method_a', '?')} {ds.attrs.get('file_a', '')}".strip()
    b = f"{ds.attrs.get('method_b', '?')} {ds.attrs.get('file_b', '')}".strip()
    head = (f"{cat:<12} {'alpha':>9} {'vbar':>9} {'w1':>9} {'l1':>7} {'overlap':>7} "
            f"{'band_shift':>10}")  # fmt: skip
    lines = [f"A: {a}", f"B: {b}", head]
    for r in flat.itertuples(index=False):
        c = getattr(r, cat)
        lines.append(f"{c!s:<12} {r.alpha:>9.4g} {r.vbar:>9.4g} {r.w1:>9.5f} {r.l1:>7.4f} "
                     f"{r.overlap:>7.4f} {r.band_shift:>+10.4f}")  # fmt: skip
    w1 = flat["w1"].to_numpy(float)
    ok = np.isfinite(w1)
    if ok.any():
        i = int(np.nanargmax(w1))
        at = flat.iloc[i]
        lines.append(
            f"w1 over {ok.sum()} of {len(w1)} slices: max {w1[i]:.5f} "
            f"({cat}={at[cat]}, alpha={at['alpha']:g}, vbar={at['vbar']:g}), "
            f"median {np.median(w1[ok]):.5f} cycles; bin width {ds.attrs.get('bin_width', '?')}"
        )
    else:
        lines.append(f"w1 over 0 of {len(w1)} slices: no slice has mass in both cubes")
    return "\n".join(lines)
