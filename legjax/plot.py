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


def density_panel(ax, ds, start, alpha, *, vmax_quantile: float = 0.99):
    """Draw ``density(phi, vbar)`` of ``ds`` at one (start, alpha) on ``ax``: vbar across, phi
    up, grey scale with brighter = denser (Fig. 4B1). Returns the ``QuadMesh``.

    The colour scale saturates at the ``vmax_quantile`` of the panel's positive densities,
    since neutrally stable continua concentrate a few bins far above the rest.
    """
    vb = ds["vbar"].values
    if "phi_bounds" in ds:
        phi_edges = np.append(ds["phi_bounds"].values[:, 0], ds["phi_bounds"].values[-1, 1])
    else:  # e.g. a theory cube that carries only the bin centres
        phi_edges = _edges(ds["phi"].values)
    d = ds["density"].sel(start=start, alpha=alpha).transpose("phi", "vbar").values
    pos = d[np.isfinite(d) & (d > 0)]
    vmax = np.quantile(pos, vmax_quantile) if pos.size else 1.0
    mesh = ax.pcolormesh(_edges(vb), phi_edges, np.nan_to_num(d), cmap="gray", vmin=0,
                         vmax=vmax, shading="flat")  # fmt: skip
    ax.set_xlim(_edges(vb)[0], _edges(vb)[-1])
    ax.set_ylim(0, 1)
    ax.set_xlabel(r"$\bar v$")
    ax.set_ylabel(rf"$\phi^*_{_START_SUB.get(start, start)}$")
    return mesh


def _save(fig, out: str | Path) -> Path:
    import matplotlib.pyplot as plt

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=130)
    plt.close(fig)
    return out


def plot_cube(ds, out: str | Path, *, vmax_quantile: float = 0.99) -> Path:
    """Draw ``density`` of a cube: one panel per (start, alpha), phi against vbar, grey scale
    (``density_panel``)."""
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
    meta = f"{ds.attrs.get('method', '')}, dt = {ds.attrs.get('dt', '')}, {ds.sizes['ic']} ICs"
    fig.suptitle(f"p($\\phi^*$) ({meta})", fontsize=10)
    return _save(fig, out)


def plot_comparison(a, b, dist, out: str | Path, *, start, alpha) -> Path:
    """Fig. 4 B1 | B2 layout: ``a``'s and ``b``'s densities at (start, alpha) side by side and
    a thin panel of ``dist.w1`` (from ``legjax.compare.distances``) against vbar.

    ``a`` and ``b`` are aligned (``legjax.compare.align``): same vbar, so the panels share it.
    """
    from matplotlib.ticker import MaxNLocator

    plt = _pyplot()
    fig, axes = plt.subplots(
        1, 3, figsize=(9.0, 3.4), constrained_layout=True,
        gridspec_kw={"width_ratios": [1, 1, 0.45]},
    )  # fmt: skip
    mech = a.attrs.get("mechanism", "?")
    for ax, ds, tag in ((axes[0], a, "A"), (axes[1], b, "B")):
        density_panel(ax, ds, start, alpha)
        meta = ds.attrs.get("method", "?")
        if "dt" in ds.attrs and meta == "euler":
            meta += f", dt = {ds.attrs['dt']:g}"
        ax.set_title(f"{tag}: {meta}", fontsize=9)
    axes[1].set_ylabel("")
    w1 = dist["w1"].sel(start=start, alpha=alpha)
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
    fig.suptitle(rf"p($\phi^*$): M{mech}, $\alpha_{mech}$ = {alpha:g}, {start} starts",
                 fontsize=10)  # fmt: skip
    return _save(fig, out)
