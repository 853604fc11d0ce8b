"""Panels of ``docs/beyond.md``: combined one-way mechanisms on a pair
(``legjax.theory.combined``) and network phase states (``legjax.theory.netmap``).

``plot_combined(ds, out)`` draws a combined chart (two swept parameters, e.g. (alpha1, alpha2)
at a fixed vbar, or (vbar, alpha1)) as four images with colour bars: the number of stable fixed
points, the measure of the neutral continua, the convergence rate (contraction per cycle of the
slowest stable point, ``combined.local_class``) and the cycles to within 1e-3.
``plot_profiles(charts, out)`` draws the same quantities along vbar for a few coupling sets
side by side (the answer to the funnel question).
``plot_fig2_states(ds, out)`` and ``plot_two_way(charts, out)`` draw network phase states
(``legjax.theory.netmap.sweep`` datasets): the hexapod's count and R3 phases of the states
against vbar, and the two-way pairs' number and class of states over (vbar, alpha).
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


# ---- network phase states (legjax.theory.netmap.sweep datasets) ------------------------------

CLASS_STYLE = {  # class -> (marker colour, marker, short letter of the two-way cells)
    "stable": ("C0", "o", "s"),
    "half-stable": ("C2", "D", "h"),
    "neutral": ("C1", "s", "n"),
    "unstable": ("C3", "x", "u"),
}


def plot_fig2_states(ds, out, *, leg: str = "R3", note: str = "") -> Path:
    """Fig. 2's multistability from the return map (a ``netmap.sweep`` dataset of the hexapod,
    one alpha): top, the number of states per class against vbar; bottom, ``leg``'s relative
    phase against the reference of every state, marker area proportional to its basin
    (fraction of the starts; unstable states, basin 0, as crosses). ``note`` goes in the
    title (e.g. the number of starts)."""
    plt = _pyplot()
    ds = ds.isel(alpha=0)
    v = ds["vbar"].values
    fig, (top, bot) = plt.subplots(2, 1, figsize=(7, 7), sharex=True, constrained_layout=True,
                                   height_ratios=(1, 2))  # fmt: skip
    for c, (col, mk, _) in CLASS_STYLE.items():
        n = ds[f"n_{c.replace('-', '_')}"].values
        if c == "stable" or n.any():
            top.plot(v, n, mk + "-", color=col, label=f"{c} states")
    # a cluster of runs needs >= 2 of them (docs/network.md): the comparable count
    two = 2 / max(int(ds.attrs.get("starts", 1)), 1) - 1e-12
    reached = ((ds["basin"] >= two) & (ds["classification"] == "stable")).sum("state").values
    top.plot(v, reached, "k:", lw=1.2, label="stable, reached by >= 2 starts")
    top.set_ylabel("phase states (count)", fontsize=9)
    top.yaxis.get_major_locator().set_params(integer=True)
    top.legend(fontsize=8)
    top.grid(alpha=0.3)
    phase = ds["phase"].sel(leg=leg).values
    cls, basin = ds["classification"].values, ds["basin"].values
    for c, (col, mk, _) in CLASS_STYLE.items():
        sel = cls == c
        if not sel.any():
            continue
        vv = np.broadcast_to(v[:, None], sel.shape)[sel]
        size = 20 + 400 * np.nan_to_num(basin[sel]) if c != "unstable" else 40
        bot.scatter(vv, phase[sel], s=size, c=col, marker=mk, alpha=0.6, label=c)
    for b in (0.1, 0.5, 1.0):  # the basin scale
        bot.scatter([], [], s=20 + 400 * b, c="grey", alpha=0.5, label=f"basin {b:g}")
    bot.set_xlabel(LABELS["vbar"], fontsize=9)
    bot.set_ylabel(f"phase of {leg} against {ds.attrs.get('reference', 'L3')}\n"
                   "(onset time / reference cycle, cycles)", fontsize=9)  # fmt: skip
    bot.legend(fontsize=8, ncol=2, labelspacing=1.4, borderpad=1.0)
    bot.grid(alpha=0.3)
    fig.suptitle("Fig. 2 phase states: attracting states of the hexapod's exact return map vs "
                 f"speed\n(legjax.theory.netmap, alpha = 1{note})", fontsize=10)  # fmt: skip
    return _save(fig, out)


def _cell_text(ds, a: int, v: int) -> str:
    """A two-way cell as docs/beyond.md writes it: "1s+1u" (s stable, h half-stable, n neutral,
    u unstable), "?" when some starts did not settle."""
    counts = [(int(ds[f"n_{c.replace('-', '_')}"].values[a, v]), short)
              for c, (_, _, short) in CLASS_STYLE.items()]  # fmt: skip
    parts = [f"{n}{short}" for n, short in counts if n > 0]
    text = "+".join(parts) or "-"
    return text + ("?" if ds["unresolved"].values[a, v] > 0 else "")


def plot_two_way(charts: dict[str, object], out) -> Path:
    """Two-way pairs: per ``netmap.sweep`` dataset (``charts``: title -> dataset, dims (alpha,
    vbar)) a chart over (vbar, alpha) coloured by the number of stable states, each cell
    labelled with its classes (``_cell_text``). alpha is drawn on equally spaced rows (the
    configs' values are not evenly spaced)."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(charts), figsize=(5.6 * len(charts), 4.8),
                             constrained_layout=True, squeeze=False)  # fmt: skip
    top = max(int(ds["n_stable"].max()) for ds in charts.values())
    cmap = plt.get_cmap("viridis", top + 1)
    for ax, (title, ds) in zip(axes[0], charts.items(), strict=True):
        v, a = ds["vbar"].values, ds["alpha"].values
        rows = np.arange(len(a), dtype=float)
        mesh = ax.pcolormesh(_edges(v), _edges(rows), ds["n_stable"].values, cmap=cmap,
                             vmin=-0.5, vmax=top + 0.5, shading="flat")  # fmt: skip
        for i in range(len(a)):
            for j in range(len(v)):
                dark = ds["n_stable"].values[i, j] < top
                ax.text(v[j], rows[i], _cell_text(ds, i, j), ha="center", va="center",
                        fontsize=8, color="w" if dark else "k")  # fmt: skip
        ax.set_yticks(rows, [f"{x:g}" for x in a])
        ax.set_xlabel(LABELS["vbar"], fontsize=9)
        ax.set_ylabel(ds.attrs.get("alpha_label", "alpha (sweep.alpha factor)"), fontsize=9)
        ax.set_title(title, fontsize=9)
        cb = fig.colorbar(mesh, ax=ax, ticks=range(top + 1), shrink=0.9, pad=0.02)
        cb.set_label("stable phase states (count)", fontsize=8)
    fig.suptitle("Two-way pairs L1 <-> L2: phase states of the network return map "
                 f"({charts and next(iter(charts.values())).attrs.get('starts')} starts per cell)"
                 "\ncells: s stable, h half-stable, n neutral continuum, u unstable (solved); "
                 "? some starts unresolved", fontsize=10)  # fmt: skip
    return _save(fig, out)
