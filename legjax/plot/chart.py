"""Draw a parameter chart (``legjax.theory.chart.run_chart``) the way Figs. 4A, 5A and 6A do.

``plot_chart(ds, out)`` writes one PNG with

A. the chart: vbar across, alpha up (the paper's orientation: for M1 the n-th thick gray
   boundary counts "from the bottom", alpha1 <= 0; for M2 "from the top"), the regions of
   equal ``signature`` (equal form of Sigma_r and Sigma_p) in categorical colours, adjacent
   regions never sharing one; at the centroid of every sizeable area of equal (iterations,
   pieces of Sigma_r*) the label ``iterations/pieces`` (the two numbers of Figs. 4A / 5A;
   "lim", "per", "none", "chat" where the iterations are not finite); hatching where some
   start ends periodic (xx), unconverged after n_max cycles (//) or chattering (\\\\); the
   multiple-stepping area outlined (red dashes); and the closed-form boundaries of
   ``legjax.theory.boundaries.curves`` (the formulas of
   ``legjax.theory.paper``), each within its domain:
   black = region boundaries, thick gray = iteration boundaries, thin gray = piece-count
   boundaries, dash-dot = the printed multiple-stepping boundary, red dotted = the exact
   counterparts found by ``legjax.theory.boundaries`` where they differ from the printed ones;
B. the iterations to reach Sigma* as an image with contour lines between the counts, cells
   without a finite count coloured by status (limit, periodic, none, chatter);
C. beside them, Sigma_r* and Sigma_p* (``theory.asymptotic``) at 2-3 sample points (numbered
   on the charts; default one per main region), drawn like Fig. 3C (``figures.map_segments``:
   gray = image protracting, black = retracting, dashed = not converged).

matplotlib is imported lazily (Agg backend).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from legjax.plot.density import _edges
from legjax.theory import boundaries

# one point per main region of each chart (Figs. 4A-6A): M1 I, II and below -D vbar /
# -D/(vbar+1); M2 III, II, I; M3 I, II, III
DEFAULT_POINTS = {
    1: [(0.3, -0.3), (0.9, -0.5), (0.85, -1.5)],
    2: [(0.5, 0.25), (0.7, 0.55), (0.5, 1.5)],
    3: [(0.9, 0.5), (0.3, 0.8), (0.15, 1.2)],
}
_STATUS_ABBR = {1: "lim", 2: "per", 3: "none", 4: "chat"}
_STATUS_COLORS = {1: "#cfe3f5", 2: "#f8c99b", 3: "#bdbdbd", 4: "#f4a6a6"}
_HATCH = {2: ("xx", "periodic orbit"), 3: ("//", "none (not converged)"), 4: ("\\\\", "chatter")}


def _geometric(a: np.ndarray) -> int:
    """+1 / -1 if ``a`` is a geometric grid of positive / negative values (the zoomed charts
    towards alpha = 0), else 0."""
    a = np.asarray(a, float)
    if len(a) < 3 or not (np.all(a > 0) or np.all(a < 0)):
        return 0
    r = np.diff(np.log(np.abs(a)))
    lin = np.diff(a)
    geo = np.allclose(r, r[0], rtol=1e-6, atol=1e-12)
    return int(np.sign(a[0])) if geo and not np.allclose(lin, lin[0], rtol=1e-6) else 0


def _scale(ax, al: np.ndarray) -> np.ndarray:
    """Put a geometric alpha grid on a log axis (mirrored for negative alpha); returns the
    cell edges in alpha."""
    g = _geometric(al)
    if g == 0:
        return _edges(al)
    if g > 0:
        ax.set_yscale("log")
        return np.exp(_edges(np.log(al)))

    def fwd(a):
        with np.errstate(all="ignore"):
            return -np.log(-np.asarray(a, float))

    def inv(y):
        return -np.exp(-np.asarray(y, float))

    ax.set_yscale("function", functions=(fwd, inv))
    return inv(_edges(fwd(al)))


def _palette() -> list:
    import matplotlib.pyplot as plt

    cols = [plt.get_cmap("tab20")(i) for i in range(1, 20, 2)]  # the light halves
    cols += [plt.get_cmap("Pastel2")(i) for i in range(8)]
    cols += [plt.get_cmap("Set3")(i) for i in range(12)]
    return cols


def region_colors(labels: np.ndarray, ncolors: int) -> np.ndarray:
    """Colour index per region label such that regions sharing an edge differ (greedy, the
    largest regions first; wraps around only if a region has >= ``ncolors`` neighbours)."""
    nlab = int(labels.max()) + 1 if labels.size else 0
    adj: list[set[int]] = [set() for _ in range(nlab)]
    for a, b in ((labels[1:, :], labels[:-1, :]), (labels[:, 1:], labels[:, :-1])):
        d = a != b
        for u, v in zip(a[d].ravel(), b[d].ravel(), strict=True):
            adj[u].add(int(v))
            adj[v].add(int(u))
    size = np.bincount(labels.ravel(), minlength=nlab)
    color = np.full(nlab, -1)
    for lab in np.argsort(-size, kind="stable"):
        used = {color[v] for v in adj[lab] if color[v] >= 0}
        free = [k for k in range(ncolors) if k not in used]
        color[lab] = free[0] if free else lab % ncolors
    return color


def _labels(ds) -> list[tuple[float, float, str]]:
    """(vbar, alpha, text) at the centroids of the sizeable areas of equal (iterations,
    pieces of Sigma_r*, status), largest first, none closer than a few cells to another."""
    from scipy import ndimage

    t = ds.transpose("vbar", "alpha", ...)
    it = t["iterations"].values
    pc = t["pieces_asymptotic"].sel(start="retraction").values
    st = t["status"].values
    key = (it.astype(np.int64) + 1) * 100000 + pc.astype(np.int64) * 8 + st
    nv, na = key.shape
    min_cells = max(4, int(0.002 * nv * na))
    spacing = max(2.0, min(nv, na) / 14)
    comps = []
    for k in np.unique(key):
        lab, n = ndimage.label(key == k)
        if n == 0:
            continue
        sizes = np.bincount(lab.ravel())[1:]
        for q in np.flatnonzero(sizes >= min_cells):
            ii, jj = np.nonzero(lab == q + 1)
            ci, cj = ii.mean(), jj.mean()
            m = np.argmin((ii - ci) ** 2 + (jj - cj) ** 2)  # a member cell (non-convex areas)
            comps.append((sizes[q], ii[m], jj[m]))
    comps.sort(key=lambda c: -c[0])
    placed: list[tuple[int, int]] = []
    out = []
    vb, al = t["vbar"].values, t["alpha"].values
    for _, i, j in comps:
        if any((i - p) ** 2 + (j - q) ** 2 < spacing**2 for p, q in placed):
            continue
        placed.append((i, j))
        n = int(it[i, j])
        txt = f"{n if n >= 0 else _STATUS_ABBR.get(int(st[i, j]), '?')}/{int(pc[i, j])}"
        out.append((float(vb[i]), float(al[j]), txt))
        if len(out) >= 60:
            break
    return out


def _overlay(ax, ds, cl, *, legend: dict) -> None:
    vb, al = ds["vbar"].values, ds["alpha"].values
    vr, ar = (float(vb.min()), float(vb.max())), (float(al.min()), float(al.max()))
    style = {
        ("paper", "region"): dict(color="k", lw=1.6, ls="-", zorder=6),
        ("paper", "iteration"): dict(color="0.45", lw=3.2, ls="-", alpha=0.75, zorder=5),
        ("paper", "pieces"): dict(color="0.5", lw=0.9, ls="-", zorder=5),
        ("paper", "multiple_stepping"): dict(color="k", lw=1.3, ls="-.", zorder=6),
    }
    names = {
        ("paper", "region"): "region boundary (paper)",
        ("paper", "iteration"): "iteration boundary (paper)",
        ("paper", "pieces"): "piece-count boundary (paper)",
        ("paper", "multiple_stepping"): "multiple stepping (paper, as printed)",
    }
    for cv in cl:
        v, a = cv.points(vr, ar)
        if not np.isfinite(v).any():
            continue
        key = (cv.source, cv.family)
        kw = style.get(key, dict(color="C3", lw=1.1, ls=":", zorder=7))
        label = names.get(key, "exact / corrected (legjax.theory.boundaries)")
        (line,) = ax.plot(v, a, **kw)
        legend.setdefault(label, line)


def _maps_panel(ax_r, ax_p, ds, k, v, a) -> None:
    from legjax import theory
    from legjax.plot.figures import map_segments

    mech = int(ds.attrs.get("mechanism", 1))
    geom = {key: float(ds.attrs[key]) for key in ("iaep", "ipep", "c", "vp") if key in ds.attrs}
    n_max = int(ds.attrs.get("n_max", 60))
    lo, hi = sorted((geom.get("ipep", -1.0), geom.get("iaep", 1.0)))
    for ax, start, sub in ((ax_r, "retraction", "r"), (ax_p, "protraction", "p")):
        m = theory.asymptotic(mech, v, a, start, n_max=n_max, **geom)
        xy, prot, conv = map_segments(m)
        ys = xy[:, :, 1]
        y0 = min(lo, float(np.min(ys))) if ys.size else lo
        y1 = max(hi, float(np.max(ys))) if ys.size else hi
        pad = 0.03 * (y1 - y0)
        ax.plot([y0 - pad, y1 + pad], [y0 - pad, y1 + pad], color="0.8", lw=0.5, ls="--")
        for seg, pr, cv in zip(xy, prot, conv, strict=True):
            ax.plot(seg[:, 0], seg[:, 1], color="0.62" if pr else "0.0", lw=1.6,
                    ls="-" if cv else (0, (2, 1.5)), solid_capstyle="butt")  # fmt: skip
        ax.set_xlim(y0 - pad, y1 + pad)
        ax.set_ylim(y0 - pad, y1 + pad)
        ax.set_aspect("equal", adjustable="box")
        ax.tick_params(labelsize=6)
        status = sorted({p.status for p in m.pieces})
        ax.set_title(rf"{k}: $\Sigma^*_{sub}$  ({len(m)} pieces, {'/'.join(status)})",
                     fontsize=7, loc="left")  # fmt: skip
    ax_r.set_ylabel(rf"$\bar v$={v:g}, $\alpha_{mech}$={a:g}", fontsize=7)


def _points(ds, points) -> list[tuple[float, float]]:
    if points is not None:
        return [(float(v), float(a)) for v, a in points]
    mech = int(ds.attrs.get("mechanism", 1))
    vb, al = ds["vbar"].values, ds["alpha"].values
    inside = [(v, a) for v, a in DEFAULT_POINTS.get(mech, [])
              if vb.min() <= v <= vb.max() and al.min() <= a <= al.max()]  # fmt: skip
    return inside or [(float(np.median(vb)), float(np.median(al)))]


def plot_chart(ds, out, *, points=None, derived: bool = True, n_iter: int = 8,
               n_thin: int = 5) -> Path:  # fmt: skip
    """Draw chart Dataset ``ds`` (panels A-C of the module docstring) to the PNG ``out``.

    points: [(vbar, alpha), ...] where Sigma_r* and Sigma_p* are drawn (default: one per
    main region, ``DEFAULT_POINTS``, those inside the chart). derived: also draw the exact
    counterparts of misprinted boundaries (red dotted). n_iter / n_thin: how many curves of
    the infinite thick / thin gray families. Returns the Path written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.patches import Patch

    ds = ds.sortby("vbar").sortby("alpha")
    mech = int(ds.attrs.get("mechanism", 1))
    geom = {k: float(ds.attrs[k]) for k in ("iaep", "ipep", "c") if k in ds.attrs}
    vb, al = ds["vbar"].values.astype(float), ds["alpha"].values.astype(float)
    ve = _edges(vb)
    t = ds.transpose("vbar", "alpha", ...)
    labels, names = boundaries.region_labels(ds)
    pal = _palette()
    col = region_colors(labels, len(pal))
    pts = _points(ds, points)
    cl = [cv for cv in boundaries.curves(mech, **geom, n_iter=n_iter, n_thin=n_thin,
                                         derived=derived)]  # fmt: skip
    status = t["status"].values
    it = t["iterations"].values
    ms = t["multiple_stepping"].values
    nrows = max(len(pts), 2)
    with plt.rc_context({"hatch.color": "0.25", "hatch.linewidth": 0.6}):
        fig = plt.figure(figsize=(17.0, 7.8), layout="constrained")
        gs = fig.add_gridspec(nrows, 4, width_ratios=[3.0, 3.0, 1.05, 1.05])
        ax_a = fig.add_subplot(gs[:, 0])
        ax_b = fig.add_subplot(gs[:, 1], sharex=ax_a, sharey=ax_a)
        ae = _scale(ax_a, al)
        # A: regions
        cmap = ListedColormap(pal)
        norm = BoundaryNorm(np.arange(len(pal) + 1) - 0.5, len(pal))
        ax_a.pcolormesh(ve, ae, col[labels].T, cmap=cmap, norm=norm, shading="flat",
                        rasterized=True)  # fmt: skip
        legend: dict = {}
        two_d = len(vb) > 1 and len(al) > 1
        for s, (hatch, what) in _HATCH.items():
            mask = status == s
            if mask.any() and two_d:
                ax_a.contourf(vb, al, mask.T.astype(float), levels=[0.5, 1.5], colors="none",
                              hatches=[hatch])  # fmt: skip
                legend[what] = Patch(facecolor="none", edgecolor="0.25", hatch=hatch, lw=0)
        if ms.any() and not ms.all() and two_d:
            ax_a.contour(vb, al, ms.T.astype(float), levels=[0.5], colors="C3", linewidths=1.4,
                         linestyles="--", zorder=8)  # fmt: skip
            legend["multiple stepping (computed)"] = plt.Line2D([], [], color="C3", ls="--")
        elif ms.all():
            legend["multiple stepping everywhere"] = Patch(facecolor="none", edgecolor="none")
        _overlay(ax_a, ds, cl, legend=legend)
        for v, a, txt in _labels(ds):
            ax_a.text(
                v,
                a,
                txt,
                fontsize=6.5,
                ha="center",
                va="center",
                zorder=9,
                bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.6),
            )
        ax_a.set_title(f"A  M{mech}: {len(names)} regions (form of $\\Sigma_r$, $\\Sigma_p$)\n"
                       "labels: iterations / pieces of $\\Sigma_r^*$", fontsize=9,
                       loc="left")  # fmt: skip
        # B: iterations
        fin = np.where(it >= 0, it, np.nan).astype(float)
        top = max(2.0, float(np.nanmax(fin)) if np.isfinite(fin).any() else 2.0)
        mesh = ax_b.pcolormesh(ve, ae, np.log1p(fin).T, cmap="viridis", vmin=0,
                               vmax=np.log1p(top), shading="flat", rasterized=True)  # fmt: skip
        for s, c in _STATUS_COLORS.items():
            mask = (it < 0) & (status == s)
            if mask.any():
                ax_b.pcolormesh(
                    ve,
                    ae,
                    np.where(mask, 1.0, np.nan).T,
                    cmap=ListedColormap([c]),
                    shading="flat",
                    rasterized=True,
                )
                legend.setdefault(f"no finite count: {_STATUS_ABBR[s]}",
                                  Patch(facecolor=c, edgecolor="none"))  # fmt: skip
        if two_d and np.isfinite(fin).any():
            lv = np.arange(1, min(int(top), 40)) + 0.5
            ax_b.contour(vb, al, np.nan_to_num(fin, nan=-1).T, levels=lv, colors="w",
                         linewidths=0.5)  # fmt: skip
        _overlay(ax_b, ds, [cv for cv in cl if cv.family in ("iteration", "region")],
                 legend=legend)  # fmt: skip
        cb = fig.colorbar(mesh, ax=ax_b, shrink=0.6, pad=0.01)
        ticks = [n for n in (0, 1, 2, 3, 5, 10, 20, 30, 60, 100, 200) if n <= top]
        cb.set_ticks(np.log1p(ticks))
        cb.set_ticklabels([str(n) for n in ticks])
        cb.set_label("iterations to reach Sigma*", fontsize=8)
        ax_b.set_title("B  iterations to reach $\\Sigma^*$\n(white contours between counts)",
                       fontsize=9, loc="left")  # fmt: skip
        for ax in (ax_a, ax_b):
            ax.set_xlim(ve[0], ve[-1])
            ax.set_ylim(ae[0], ae[-1])
            ax.set_xlabel(r"$\bar v$")
            for k, (v, a) in enumerate(pts, 1):
                ax.plot(v, a, "o", ms=9, mfc="white", mec="k", zorder=10)
                ax.text(v, a, str(k), fontsize=7, ha="center", va="center", zorder=11)
        ax_a.set_ylabel(rf"$\alpha_{mech}$")
        # C: sample maps
        for k, (v, a) in enumerate(pts, 1):
            _maps_panel(fig.add_subplot(gs[k - 1, 2]), fig.add_subplot(gs[k - 1, 3]), ds,
                        k, v, a)  # fmt: skip
        fig.legend(list(legend.values()), list(legend), loc="outside lower center",
                   ncol=min(5, max(1, len(legend))), fontsize=7.5, frameon=False)  # fmt: skip
        fig.suptitle(f"Parameter chart of M{mech} ({len(vb)} x {len(al)}, nx = "
                     f"{ds.attrs.get('nx', '?')}, n_max = {ds.attrs.get('n_max', '?')})",
                     fontsize=10)  # fmt: skip
        out = Path(out)
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
            fig.savefig(out, dpi=120)
        finally:
            plt.close(fig)
    return out


def plot_compression(charts, out) -> Path:
    """Relative-phase landscapes (issue 5): the ``compression`` field of each chart (fraction
    of start positions of both families whose phi* lies within the chart's ``band`` of
    vbar/(vbar+1), the paper's "phase compression") as an image over (vbar, alpha), one panel
    per chart, brighter = more compression."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(charts), figsize=(4.2 * len(charts), 3.6), squeeze=False,
                             constrained_layout=True)  # fmt: skip
    for ax, ds in zip(axes[0], charts, strict=True):
        v, a = ds["vbar"].values, ds["alpha"].values
        mesh = ax.pcolormesh(_edges(v), _edges(a), ds["compression"].values.T, cmap="gray",
                             vmin=0, vmax=1, shading="flat")  # fmt: skip
        mech = ds.attrs.get("mechanism", "?")
        ax.set_title(f"M{mech}: fraction within {ds.attrs.get('band', 0.05):g} of "
                     r"$\bar v/(\bar v+1)$", fontsize=9)  # fmt: skip
        ax.set_xlabel(r"$\bar v$")
        ax.set_ylabel(rf"$\alpha_{mech}$")
    fig.colorbar(mesh, ax=axes[0, -1], label="phase compression")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
