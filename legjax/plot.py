"""Paper-style figures of density cubes (Fig. 4B1 layout: vbar across, phi up, brighter = more
likely). matplotlib is imported lazily so ``import legjax`` stays light."""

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


def plot_cube(ds, out: str | Path, *, vmax_quantile: float = 0.99) -> Path:
    """Draw ``density`` of a cube: one panel per (start, alpha), phi against vbar, grey scale.

    The colour scale of each panel saturates at its ``vmax_quantile`` of positive densities,
    since neutrally stable continua concentrate a few bins far above the rest.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    starts, alphas = list(ds["start"].values), list(ds["alpha"].values)
    fig, axes = plt.subplots(
        len(alphas), len(starts), figsize=(3.6 * len(starts), 3.2 * len(alphas)),
        squeeze=False, constrained_layout=True,
    )  # fmt: skip
    vb = ds["vbar"].values
    phi_edges = np.append(ds["phi_bounds"].values[:, 0], ds["phi_bounds"].values[-1, 1])
    mech = ds.attrs.get("mechanism", "?")
    for i, a in enumerate(alphas):
        for j, s in enumerate(starts):
            ax = axes[i, j]
            d = ds["density"].sel(start=s, alpha=a).transpose("phi", "vbar").values
            pos = d[np.isfinite(d) & (d > 0)]
            vmax = np.quantile(pos, vmax_quantile) if pos.size else 1.0
            ax.pcolormesh(_edges(vb), phi_edges, np.nan_to_num(d), cmap="gray", vmin=0,
                          vmax=vmax, shading="flat")  # fmt: skip
            ax.set_xlim(_edges(vb)[0], _edges(vb)[-1])
            ax.set_ylim(0, 1)
            ax.set_xlabel(r"$\bar v$")
            ax.set_ylabel(rf"$\phi^*_{_START_SUB.get(s, s)}$")
            ax.set_title(rf"M{mech}, $\alpha_{mech}$ = {a:g}, {s} starts", fontsize=9)
    meta = f"{ds.attrs.get('method', '')}, dt = {ds.attrs.get('dt', '')}, {ds.sizes['ic']} ICs"
    fig.suptitle(f"p($\\phi^*$) ({meta})", fontsize=10)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=130)
    plt.close(fig)
    return out
