"""Paper-style figures of density cubes (Fig. 4B1 layout: vbar across, phi up, brighter = more
likely), and of two cubes side by side with their W1 distance (Fig. 4 B1 | B2). matplotlib is
imported lazily so ``import legjax`` stays light."""

from __future__ import annotations

from pathlib import Path

import numpy as np

_START_SUB = {"retraction": "r", "protraction": "p"}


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


def density_panel(ax, ds, start, alpha, *, leg=None, vmax_quantile: float = 0.99):
    """Draw ``density(phi, vbar)`` of ``ds`` at one (start, alpha) on ``ax`` (network cubes:
    start None, one ``leg``): vbar across, phi up, grey scale with brighter = denser (Fig.
    4B1). Returns the ``QuadMesh``.

    The colour scale saturates at the ``vmax_quantile`` of the panel's positive densities,
    since neutrally stable continua concentrate a few bins far above the rest.
    """
    vb = ds["vbar"].values
    if "phi_bounds" in ds:
        phi_edges = np.append(ds["phi_bounds"].values[:, 0], ds["phi_bounds"].values[-1, 1])
    else:  # e.g. a theory cube that carries only the bin centres
        phi_edges = _edges(ds["phi"].values)
    at = {k: v for k, v in (("start", start), ("alpha", alpha), ("leg", leg)) if v is not None}
    d = ds["density"].sel(at).transpose("phi", "vbar").values
    pos = d[np.isfinite(d) & (d > 0)]
    vmax = np.quantile(pos, vmax_quantile) if pos.size else 1.0
    mesh = ax.pcolormesh(_edges(vb), phi_edges, np.nan_to_num(d), cmap="gray", vmin=0,
                         vmax=vmax, shading="flat")  # fmt: skip
    ax.set_xlim(_edges(vb)[0], _edges(vb)[-1])
    ax.set_ylim(0, 1)
    ax.set_xlabel(r"$\bar v$")
    ax.set_ylabel(r"$\phi^*$" if start is None else rf"$\phi^*_{_START_SUB.get(start, start)}$")
    return mesh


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


def plot_network(ds, out: str | Path, *, alpha=None, vmax_quantile: float = 0.99) -> Path:
    """Fig. 2 layout for a network cube: one density panel per phased leg (phase relative to
    the reference leg), the hexapod's legs placed as on the body (rows front to back, L left,
    R right, the reference's panel left empty), other networks in a row-major grid. The
    discussion's curves (``discussion_curves``) are overlaid as thin lines."""
    plt = _pyplot()
    legs = [str(v) for v in ds["leg"].values]
    ref = ds.attrs.get("reference_leg", "")
    alpha = float(ds["alpha"].values[0]) if alpha is None else alpha
    body = [f"{s}{i}" for s in "LR" for i in (1, 2, 3)]
    if set(legs) | {ref} == set(body):
        place = {leg: (int(leg[1]) - 1, "LR".index(leg[0])) for leg in legs}
        nrow, ncol = 3, 2
    else:
        ncol = min(3, len(legs))
        nrow = -(-len(legs) // ncol)
        place = {leg: divmod(k, ncol) for k, leg in enumerate(legs)}
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.4 * ncol, 2.7 * nrow), squeeze=False,
                             constrained_layout=True)  # fmt: skip
    used = set()
    for leg in legs:
        r, c = place[leg]
        ax = axes[r, c]
        used.add((r, c))
        density_panel(ax, ds, None, alpha, leg=leg, vmax_quantile=vmax_quantile)
        curve = discussion_curves(leg, ref, ds["vbar"].values)
        if curve is not None:
            v = ds["vbar"].values.astype(float)
            jump = np.flatnonzero(np.abs(np.diff(curve)) > 0.5) + 1  # mod-1 wrap: no line
            ax.plot(np.insert(v, jump, np.nan), np.insert(curve, jump, np.nan),
                    color="tab:red", lw=0.5, ls=(0, (4, 3)), alpha=0.9)  # fmt: skip
        ax.set_title(f"{leg} (relative to {ref})", fontsize=9)
    for r in range(nrow):
        for c in range(ncol):
            if (r, c) not in used:
                axes[r, c].axis("off")
    if ref in body and len(place) == 5:  # the hexapod's reference leg has its own cell
        ax = axes[int(ref[1]) - 1, "LR".index(ref[0])]
        ax.text(0.5, 0.5, f"{ref}: reference leg", ha="center", va="center", fontsize=9,
                transform=ax.transAxes)  # fmt: skip
    meta = (
        f"{ds.attrs.get('network', '')} network, alpha = {alpha:g}, "
        f"{ds.attrs.get('method', '')}, dt = {ds.attrs.get('dt', '')}, {ds.sizes['ic']} ICs"
    )
    fig.suptitle(f"p($\\phi^*$) ({meta})", fontsize=10)
    return _save(fig, out)


def plot_cube(ds, out: str | Path, *, vmax_quantile: float = 0.99) -> Path:
    """Draw ``density`` of a cube: one panel per (start, alpha), phi against vbar, grey scale
    (``density_panel``); a network cube (with a ``leg`` dim) as ``plot_network``."""
    if "leg" in ds.dims:
        return plot_network(ds, out, vmax_quantile=vmax_quantile)
    plt = _pyplot()
    starts, alphas = list(ds["start"].values), list(ds["alpha"].values)
    fig, axes = plt.subplots(
        len(alphas), len(starts), figsize=(3.6 * len(starts), 3.2 * len(alphas)),
        squeeze=False, constrained_layout=True,
    )  # fmt: skip
    mech = ds.attrs.get("mechanism", "?")
    for i, a in enumerate(alphas):
        for j, s in enumerate(starts):
            ax = axes[i, j]
            density_panel(ax, ds, s, a, vmax_quantile=vmax_quantile)
            ax.set_title(rf"M{mech}, $\alpha_{mech}$ = {a:g}, {s} starts", fontsize=9)
    if "ic" in ds.sizes:
        meta = f"{ds.attrs.get('method', '')}, dt = {ds.attrs.get('dt', '')}, {ds.sizes['ic']} ICs"
    else:  # a theory cube: exact densities, no runs
        meta = ds.attrs.get("method", "theory")
    fig.suptitle(f"p($\\phi^*$) ({meta})", fontsize=10)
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
        1, 3, figsize=(9.0, 3.4), constrained_layout=True,
        gridspec_kw={"width_ratios": [1, 1, 0.45]},
    )  # fmt: skip
    mech = a.attrs.get("mechanism", "?")
    for ax, ds, tag in ((axes[0], a, "A"), (axes[1], b, "B")):
        density_panel(ax, ds, start, alpha, leg=leg)
        meta = ds.attrs.get("method", "?")
        if "dt" in ds.attrs and meta == "euler":
            meta += f", dt = {ds.attrs['dt']:g}"
        ax.set_title(f"{tag}: {meta}", fontsize=9)
    axes[1].set_ylabel("")
    at = {k: v for k, v in (("start", start), ("alpha", alpha), ("leg", leg)) if v is not None}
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
