"""Panels of ``docs/beyond.md``: combined one-way mechanisms on a pair
(``legjax.theory.combined``).

``plot_combined(ds, out)`` draws a combined chart (two swept parameters, e.g. (alpha1, alpha2)
at a fixed vbar, or (vbar, alpha1)) as four images with colour bars: the number of stable fixed
points, the measure of the neutral continua, the convergence rate (contraction per cycle of the
slowest stable point, ``combined.local_class``) and the cycles to within 1e-3.
``plot_profiles(charts, out)`` draws the same quantities along vbar for a few coupling sets
side by side (the answer to the funnel question).
matplotlib is imported lazily (Agg backend).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from legjax.plot.density import _edges, _pyplot, _save

# axis labels with units: positions (and so the PEP shifts alpha) in config units, IAEP-IPEP
# = D; vbar = -v_r / v_p is dimensionless
LABELS = {
    "vbar": r"$\bar v = -v_r/v_p$ (dimensionless)",
    "alpha1": r"$\alpha_1$ (M1 PEP shift, position units)",
    "alpha2": r"$\alpha_2$ (M2 PEP shift, position units)",
    "alpha3": r"$\alpha_3$ (M3 gain, position units)",
}
PANELS = (
    ("n_stable", "stable fixed points of $\\Sigma$ (count)", "viridis"),
    ("neutral", "neutral continua, measure / D\n(retracting + protracting states)", "magma"),
    ("rate", "convergence rate: contraction per cycle\nof the slowest stable point", "cividis"),
    ("cycles_state", "cycles until the state stays\nwithin 1e-3 of x* (max over basin)", "plasma"),
)


def _fixed_text(ds) -> str:
    """The scalar coordinates (fixed parameters) as text."""
    names = {"vbar": "vbar", "alpha1": "a1", "alpha2": "a2", "alpha3": "a3"}
    return ", ".join(f"{names.get(k, k)} = {float(ds[k]):g}" for k in ds.coords
                     if ds[k].ndim == 0)  # fmt: skip


def _field(ds, name: str) -> np.ndarray:
    if name == "neutral":
        return (ds["neutral_r"] + ds["neutral_p"]).values
    v = ds[name].values.astype(float)
    return np.where(v < 0, np.nan, v) if name.startswith("cycles") else v


def plot_combined(ds, out, *, mark=None) -> Path:
    """Four panels of a combined chart (``PANELS``); ``mark``: a (x, y) point to circle (in
    the chart's two dims, first dim across). White cells: no stable fixed point."""
    plt = _pyplot()
    d0, d1 = ds["n_stable"].dims
    x, y = ds[d0].values, ds[d1].values
    fig, axes = plt.subplots(2, 2, figsize=(10, 8), constrained_layout=True)
    for ax, (name, label, cmap) in zip(axes.ravel(), PANELS, strict=True):
        z = _field(ds, name)
        kw = {"vmin": 0, "vmax": 1} if name == "rate" else {}
        mesh = ax.pcolormesh(_edges(x), _edges(y), z.T, cmap=cmap, shading="flat", **kw)
        cb = fig.colorbar(mesh, ax=ax, shrink=0.9, pad=0.02)
        cb.set_label(label, fontsize=8)
        cb.ax.tick_params(labelsize=7)
        ax.set_xlabel(LABELS.get(d0, d0), fontsize=9)
        ax.set_ylabel(LABELS.get(d1, d1), fontsize=9)
        ax.set_title(label.replace("\n", " "), fontsize=9)
        if mark is not None:
            ax.plot(*mark, "o", mfc="none", mec="red", ms=9, mew=1.5)
    fig.suptitle(f"{ds.attrs.get('title', 'combined chart')}; {_fixed_text(ds)}\n"
                 "fixed sets in exact rationals; basins by float iteration of the exact "
                 f"maps ({ds.attrs.get('nx')} starts per colour)", fontsize=10)  # fmt: skip
    return _save(fig, out)


def plot_profiles(charts: dict[str, object], out) -> Path:
    """Along vbar, one line per coupling set (``charts``: label -> a combined chart with dims
    (vbar, <one alpha>) of length 1 in the alpha, or a 1-D slice over vbar): neutral measure,
    stable basin, multiplier and cycles to within 1e-3 (state and phase)."""
    plt = _pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(10, 7.5), sharex=True, constrained_layout=True)
    rows = (
        (("neutral_r", "-"), ("neutral_p", "--")),
        (("basin_stable", "-"),),
        (("mult_left", "-"), ("mult_right", "--")),
        (("cycles_state", "-"), ("cycles_phase", ":")),
    )
    ylabels = ("neutral continua, measure / D\n(solid: retracting, dashed: protracting)",
               "fraction of starts (both colours)\nconverging to a stable point",
               "multipliers of the slowest stable\npoint (solid: left, dashed: right)",
               "cycles to within 1e-3\n(solid: state x, dotted: onset phase)")  # fmt: skip
    for k, (label, ds) in enumerate(charts.items()):
        ds = ds.squeeze(drop=False)
        v = ds["vbar"].values
        for ax, fields in zip(axes.ravel(), rows, strict=True):
            for name, ls in fields:
                z = ds[name].values.astype(float)
                z = np.where(z < 0, np.nan, z) if name.startswith("cycles") else z
                ax.plot(v, z, ls, color=f"C{k}", label=label if ls == "-" else None)
    for ax, yl in zip(axes.ravel(), ylabels, strict=True):
        ax.set_ylabel(yl, fontsize=8.5)
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel(LABELS["vbar"], fontsize=9)
    axes[1, 0].plot(v, -v, "k:", lw=0.8, label=r"$-\bar v$ (closed form)")
    axes[0, 0].set_title("neutral continua (the funnel)", fontsize=9)
    axes[0, 1].set_title("basin of the stable fixed point", fontsize=9)
    axes[1, 0].set_title("multipliers (one-sided slopes of Sigma)", fontsize=9)
    axes[1, 1].set_title("convergence", fontsize=9)
    axes[0, 1].legend(fontsize=8)
    axes[1, 0].legend(fontsize=8)
    fig.suptitle("L1 -> L2, one-way couplings combined: fixed sets of the exact return map vs "
                 "speed", fontsize=10)  # fmt: skip
    return _save(fig, out)
