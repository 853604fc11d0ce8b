"""Paper-style figures of density cubes (Fig. 4B1 layout: vbar across, phi up, brighter = more
likely), and of two cubes side by side with their W1 distance (Fig. 4 B1 | B2). matplotlib is
imported lazily so ``import legjax`` stays light."""

from __future__ import annotations

from pathlib import Path

import numpy as np

_START_SUB = {"retraction": "r", "protraction": "p"}
SPEED_LABEL = r"normalized speed $\bar v = |v_r|/v_p$"
DENSITY_LABEL = "density (1/cycle; saturated)"


def _edges(c: np.ndarray) -> np.ndarray:
    """Cell edges around sorted centres (half-way points, extrapolated at both ends)."""
    c = np.asarray(c, float)
    if len(c) == 1:
        w = 0.05 * max(abs(c[0]), 1.0)
        return np.array([c[0] - w, c[0] + w])
    mid = 0.5 * (c[1:] + c[:-1])
    return np.concatenate([[2 * c[0] - mid[0]], mid, [2 * c[-1] - mid[-1]]])


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def density_panel(ax, ds, start, alpha, *, leg=None, vmax_quantile: float = 0.99, vmax=None):
    """Draw ``density(phi, vbar)`` of ``ds`` at one (start, alpha) on ``ax`` (network cubes:
    start None, one ``leg``): vbar across, phi up, grey scale with brighter = denser (Fig.
    4B1). Returns the ``QuadMesh``.

    The colour scale saturates at ``vmax`` (default: the ``vmax_quantile`` of the panel's
    positive densities, since neutrally stable continua concentrate a few bins far above the
    rest); pass one ``vmax`` (``shared_vmax``) to give several panels one scale.
    """
    vb = ds["vbar"].values
    if "phi_bounds" in ds:
        phi_edges = np.append(ds["phi_bounds"].values[:, 0], ds["phi_bounds"].values[-1, 1])
    else:  # e.g. a theory cube that carries only the bin centres
        phi_edges = _edges(ds["phi"].values)
    at = {k: v for k, v in (("start", start), ("alpha", alpha), ("leg", leg)) if v is not None}
    d = ds["density"].sel(at).transpose("phi", "vbar").values
    if vmax is None:
        vmax = shared_vmax(d, vmax_quantile)
    mesh = ax.pcolormesh(_edges(vb), phi_edges, np.nan_to_num(d), cmap="gray", vmin=0,
                         vmax=vmax, shading="flat")  # fmt: skip
    ax.set_xlim(_edges(vb)[0], _edges(vb)[-1])
    ax.set_ylim(0, 1)
    ax.set_xlabel(SPEED_LABEL)
    sym = r"\phi^*" if start is None else rf"\phi^*_{_START_SUB.get(start, start)}"
    ax.set_ylabel(rf"relative phase ${sym}$ (cycles)")
    return mesh


def shared_vmax(densities, vmax_quantile: float = 0.99) -> float:
    """The ``vmax_quantile`` of the positive finite values of ``densities`` (an array, or a
    list of them): the top of one grey scale shared by several panels (1.0 if none)."""
    many = densities if isinstance(densities, list) else [densities]
    vals = np.concatenate([np.ravel(np.asarray(d, float)) for d in many])
    pos = vals[np.isfinite(vals) & (vals > 0)]
    return float(np.quantile(pos, vmax_quantile)) if pos.size else 1.0


def colorbar(fig, mesh, ax) -> None:
    """The density colour bar (``ax``: one axes or an array of them sharing the scale)."""
    cb = fig.colorbar(mesh, ax=ax, shrink=0.9, pad=0.02)
    cb.set_label(DENSITY_LABEL, fontsize=8)
    cb.ax.tick_params(labelsize=7)


def image_formats() -> list[str]:
    """The file suffixes matplotlib can write (png, pdf, svg, ...), without the dot."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    return sorted(FigureCanvasAgg(Figure()).get_supported_filetypes())


def _save(fig, out: str | Path) -> Path:
    import matplotlib.pyplot as plt

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=130)
    plt.close(fig)
    return out


def discussion_curves(leg: str, reference: str, vbar: np.ndarray) -> np.ndarray | None:
    """The paper's predicted asymptotic phase (Sect. 6) of a hexapod ``leg`` against
    ``reference`` = L3, or None: L2 at vbar/(vbar+1) (the rising edge, corrected from the
    printed vbar(vbar+1), ``docs/theory.md``), L1 at 2 vbar/(vbar+1) mod 1, R3 at 1/2."""
    if reference != "L3":
        return None
    vbar = np.asarray(vbar, float)
    curves = {"L2": vbar / (vbar + 1), "L1": np.mod(2 * vbar / (vbar + 1), 1.0),
              "R3": np.full_like(vbar, 0.5)}  # fmt: skip
    return curves.get(leg)


def select(ds, *, alpha=None, vbar=None, leg=None, start=None):
    """The slices of cube ``ds`` a plot shows: each argument None (all) or a list of values,
    alpha and vbar matched to the nearest coordinate (within half a grid step, or 1e-9 on a
    one-value axis), leg and start by name. A value the cube lacks is a ``CubeError`` naming
    it and the values it has."""
    from legjax.cube.io import CubeError

    picks = {}
    for dim, want in (("alpha", alpha), ("vbar", vbar)):
        if want is None:
            continue
        if dim not in ds.dims:
            raise CubeError(f"this cube has no {dim} axis")
        have = ds[dim].values.astype(float)
        tol = 0.5 * float(np.min(np.diff(np.sort(have)))) if len(have) > 1 else 1e-9
        idx = []
        for w in want:
            if not np.isfinite(float(w)):  # NaN: argmin would pick the first value
                raise CubeError(f"{dim} {float(w):g} is not in the cube (not finite)")
            k = int(np.argmin(np.abs(have - float(w))))
            if abs(have[k] - float(w)) > tol + 1e-12:
                raise CubeError(
                    f"{dim} {float(w):g} is not in the cube "
                    f"({dim}: {have.min():g} .. {have.max():g}, {len(have)} values)"
                )
            if k not in idx:  # a value named twice is shown once
                idx.append(k)
        picks[dim] = idx
    for dim, want in (("leg", leg), ("start", start)):
        if want is None:
            continue
        if dim not in ds.dims:
            raise CubeError(
                f"this cube has no {dim} axis (it is a "
                f"{'network' if 'leg' in ds.dims else 'pair'} cube)"
            )
        have = [str(v) for v in ds[dim].values]
        bad = [w for w in want if str(w) not in have]
        if bad:
            raise CubeError(f"{dim} {bad[0]!r} is not in the cube ({dim}: {', '.join(have)})")
        picks[dim] = list(dict.fromkeys(have.index(str(w)) for w in want))
    return ds.isel(picks)


def _meta(ds) -> str:
    """How a cube was made, for a title: method, dt and the number of starts where it has
    them (a theory cube has neither dt nor an ``ic`` dim)."""
    parts = [str(ds.attrs.get("method", ""))]
    if "dt" in ds.attrs and ds.attrs.get("method") != "theory":
        parts.append(f"dt = {ds.attrs['dt']}")
    if "ic" in ds.sizes:
        parts.append(f"{ds.sizes['ic']} ICs")
    return ", ".join(p for p in parts if p)


def _curve_label(leg: str) -> str:
    return {"L2": r"Sect. 6: $\bar v/(\bar v+1)$", "L1": r"Sect. 6: $2\bar v/(\bar v+1)$ mod 1",
            "R3": "Sect. 6: 1/2"}.get(leg, "Sect. 6")  # fmt: skip


def draw_discussion_curve(ax, leg: str, ref: str, vbar) -> bool:
    """Overlay the discussion's predicted phase of ``leg`` (``discussion_curves``) as a thin
    dashed red line with a legend entry; False if the paper predicts none."""
    curve = discussion_curves(leg, ref, vbar)
    if curve is None:
        return False
    v = np.asarray(vbar, float)
    jump = np.flatnonzero(np.abs(np.diff(curve)) > 0.5) + 1  # mod-1 wrap: no line
    ax.plot(np.insert(v, jump, np.nan), np.insert(curve, jump, np.nan), color="tab:red",
            lw=0.6, ls=(0, (4, 3)), alpha=0.9, label=_curve_label(leg))  # fmt: skip
    ax.legend(loc="lower right", fontsize=6.5, framealpha=0.7, handlelength=2.2)
    return True


def alpha_title(ds, alpha: float) -> str:
    """What ``alpha`` is: a network cube's alpha scales a coupling group (Fig. 2's caption
    strengths at 1); a pair cube's is the mechanism's strength alpha_k."""
    if "leg" in ds.dims:
        groups = ds.attrs.get("scaled_groups", "all")
        return f"coupling scale {alpha:g} x the {groups} couplings"
    mech = ds.attrs.get("mechanism", "?")
    return rf"$\alpha_{mech}$ = {alpha:g}"


def _body_places(legs: list[str], ref: str):
    """The hexapod's legs placed as on the body (rows front to back, L left, R right), other
    networks row-major in up to 3 columns: ({leg: (row, col)}, nrow, ncol)."""
    body = [f"{s}{i}" for s in "LR" for i in (1, 2, 3)]
    if set(legs) | {ref} == set(body):
        return {leg: (int(leg[1]) - 1, "LR".index(leg[0])) for leg in legs}, 3, 2
    ncol = min(3, len(legs))
    return {leg: divmod(k, ncol) for k, leg in enumerate(legs)}, -(-len(legs) // ncol), ncol


def plot_network(ds, out: str | Path, *, alpha=None, vmax_quantile: float = 0.99) -> Path:
    """Fig. 2 layout for a network cube: one density panel per phased leg (phase relative to
    the reference leg), the hexapod's legs placed as on the body (the reference's cell
    labelled), other networks in a row-major grid; several alphas: one column per alpha, one
    row per leg. One grey scale and colour bar for all panels; the discussion's curves
    (``discussion_curves``) overlaid, with a legend."""
    plt = _pyplot()
    legs = [str(v) for v in ds["leg"].values]
    ref = ds.attrs.get("reference_leg", "")
    alphas = [float(a) for a in ds["alpha"].values] if alpha is None else [float(alpha)]
    if len(alphas) == 1:
        place, nrow, ncol = _body_places(legs, ref)
        cells = {(leg, alphas[0]): place[leg] for leg in legs}
    else:
        nrow, ncol = len(legs), len(alphas)
        cells = {(leg, a): (i, j) for i, leg in enumerate(legs) for j, a in enumerate(alphas)}
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.5 * ncol + 0.8, 2.8 * nrow), squeeze=False,
                             constrained_layout=True)  # fmt: skip
    vmax = shared_vmax([ds["density"].sel(alpha=a).values for a in alphas], vmax_quantile)
    mesh = None
    for (leg, a), (r, c) in cells.items():
        ax = axes[r, c]
        mesh = density_panel(ax, ds, None, a, leg=leg, vmax=vmax)
        draw_discussion_curve(ax, leg, ref, ds["vbar"].values)
        where = "" if len(alphas) == 1 else f", scale {a:g}"
        ax.set_title(f"{leg} (relative to {ref}){where}", fontsize=9)
    for r in range(nrow):
        for c in range(ncol):
            if (r, c) not in cells.values():
                axes[r, c].axis("off")
    if len(alphas) == 1 and ref in legs + [ref] and len(cells) == 5:
        ax = axes[int(ref[1]) - 1, "LR".index(ref[0])]  # the hexapod's reference leg's cell
        ax.text(0.5, 0.5, f"{ref}: reference leg", ha="center", va="center", fontsize=9,
                transform=ax.transAxes)  # fmt: skip
    colorbar(fig, mesh, axes)
    scale = alpha_title(ds, alphas[0]) if len(alphas) == 1 else (
        f"coupling scale x the {ds.attrs.get('scaled_groups', 'all')} couplings")  # fmt: skip
    meta = f"{ds.attrs.get('network', '')} network, {scale}, {_meta(ds)}"
    fig.suptitle(f"p($\\phi^*$) ({meta})", fontsize=10)
    return _save(fig, out)


def _slice_lines(ax, ds, start, alpha, leg=None) -> None:
    """p(phi) at each of a few vbar (``legjax plot --vbar``): one step line per speed."""
    at = {k: v for k, v in (("start", start), ("alpha", alpha), ("leg", leg)) if v is not None}
    phi = ds["phi"].values
    for v in ds["vbar"].values:
        d = ds["density"].sel(at).sel(vbar=v).values
        ax.step(phi, np.nan_to_num(d), where="mid", lw=0.9, label=rf"$\bar v$ = {float(v):.3g}")
    ax.set_xlim(0, 1)
    ax.set_xlabel(r"relative phase $\phi^*$ (cycles)")
    ax.set_ylabel(r"density $p(\phi^*)$ (1/cycle)")
    ax.legend(fontsize=6.5)


def plot_cube(ds, out: str | Path, *, vmax_quantile: float = 0.99) -> Path:
    """Draw ``density`` of a cube (select slices first with ``select``): one panel per
    (start, alpha) -- starts in rows, alphas in columns (facets) -- phi against vbar, one grey
    scale and colour bar for all panels (``density_panel``); with at most 3 vbar, p(phi)
    curves per speed instead. A network cube (with a ``leg`` dim) as ``plot_network``."""
    if "leg" in ds.dims and ds.sizes["vbar"] > 3:
        return plot_network(ds, out, vmax_quantile=vmax_quantile)
    plt = _pyplot()
    rows = [str(v) for v in ds["leg" if "leg" in ds.dims else "start"].values]
    alphas = [float(a) for a in ds["alpha"].values]
    lines = ds.sizes["vbar"] <= 3
    fig, axes = plt.subplots(len(rows), len(alphas), squeeze=False, constrained_layout=True,
                             figsize=(3.6 * len(alphas) + 0.8, 3.1 * len(rows)))  # fmt: skip
    vmax = shared_vmax(ds["density"].values, vmax_quantile)
    for i, r in enumerate(rows):
        start, leg = (None, r) if "leg" in ds.dims else (r, None)
        for j, a in enumerate(alphas):
            ax = axes[i, j]
            if lines:
                _slice_lines(ax, ds, start, a, leg)
            else:
                mesh = density_panel(ax, ds, start, a, vmax=vmax)
            what = (
                f"{r} starts"
                if leg is None
                else f"{r} relative to {ds.attrs.get('reference_leg', '')}"
            )
            ax.set_title(f"{alpha_title(ds, a)}, {what}", fontsize=9)
    if not lines:
        colorbar(fig, mesh, axes)
    meta = _meta(ds)
    who = f"M{ds.attrs['mechanism']}, " if "mechanism" in ds.attrs else ""
    fig.suptitle(f"p($\\phi^*$) ({who}{meta})", fontsize=10)
    return _save(fig, out)


def plot_comparison(a, b, dist, out: str | Path, *, start, alpha, leg=None) -> Path:
    """Fig. 4 B1 | B2 layout: ``a``'s and ``b``'s densities at (start, alpha) side by side and
    a thin panel of ``dist.w1`` (from ``legjax.cube.compare.distances``) against vbar. Network
    cubes: ``start`` None and one ``leg`` (phase relative to the reference leg).

    ``a`` and ``b`` are aligned (``legjax.cube.compare.align``): same vbar, so the panels share it.
    """
    from matplotlib.ticker import MaxNLocator

    plt = _pyplot()
    fig, axes = plt.subplots(
        1, 3, figsize=(10.0, 3.5), constrained_layout=True,
        gridspec_kw={"width_ratios": [1, 1, 0.45]},
    )  # fmt: skip
    mech = a.attrs.get("mechanism", "?")
    at = {k: v for k, v in (("start", start), ("alpha", alpha), ("leg", leg)) if v is not None}
    for ax, ds, tag in ((axes[0], a, "A"), (axes[1], b, "B")):  # each its own grey scale
        colorbar(fig, density_panel(ax, ds, start, alpha, leg=leg), ax)
        meta = ds.attrs.get("method", "?")
        if "dt" in ds.attrs and meta == "euler":
            meta += f", dt = {ds.attrs['dt']:g}"
        ax.set_title(f"{tag}: {meta}", fontsize=9)
    axes[1].set_ylabel("")
    w1 = dist["w1"].sel(at)
    bw = float(dist.attrs.get("bin_width", np.nan))
    ax = axes[2]
    ax.plot(w1["vbar"].values, w1.values, "k.-", ms=3, lw=0.8)
    ax.axhline(bw, color="0.6", lw=0.6, ls="--")  # one bin: the resolution of either density
    ax.text(1.0, bw, "1 bin ", color="0.5", fontsize=7, ha="right", va="bottom",
            transform=ax.get_yaxis_transform())  # fmt: skip
    ax.set_ylim(bottom=0)
    ax.set_xlim(axes[0].get_xlim())  # same vbar range as the images (not sharex: fewer ticks)
    ax.xaxis.set_major_locator(MaxNLocator(3))
    ax.set_xlabel(r"$\bar v$")
    ax.set_ylabel("W1 (cycles)")
    ax.set_title("W1(A, B)", fontsize=9)
    if leg is None:
        title = rf"p($\phi^*$): M{mech}, $\alpha_{mech}$ = {alpha:g}, {start} starts"
    else:
        ref = a.attrs.get("reference_leg", "?")
        net = a.attrs.get("network", "")
        title = rf"p($\phi^*$): {net} network, {leg} relative to {ref}, $\alpha$ = {alpha:g}"
    fig.suptitle(title, fontsize=10)
    return _save(fig, out)
