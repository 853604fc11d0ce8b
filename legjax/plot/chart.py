"""Draw a parameter chart (``legjax.theory.chart.run_chart``) the way Figs. 4A, 5A and 6A do.

``plot_chart(ds, out)`` writes one PNG with

A. the chart: vbar across, alpha up (the paper's orientation: for M1 the n-th thick gray
   boundary counts "from the bottom", alpha1 <= 0; for M2 "from the top"), the paper's
   regions as its text counts them (``paper_regions``: M1's five regions I-V of the form of
   Sigma_r, M2's three and M3's three, I-III), one colour each and labelled with its Roman
   numeral; M3's regions II and III dark gray and M2's transient multiple stepping light gray,
   as in Figs. 6A and 5A. The finer subdivisions are drawn inside the regions, not as regions
   of their own: the closed-form boundaries of ``legjax.theory.boundaries.curves`` (the
   formulas of ``legjax.theory.paper``), each within its domain, in the paper's style
   (black = region boundaries, thick gray = iteration boundaries, thin gray = piece-count
   boundaries; dash-dot = the printed multiple-stepping boundary; red dotted = the exact
   counterparts found by ``legjax.theory.boundaries`` where they differ from the printed
   ones), and at the centroid of every sizeable area of equal (iterations, pieces of
   Sigma_r*) the label ``iterations/pieces`` (the two numbers of Figs. 4A / 5A; "lim", "per",
   "none", "chat" where the iterations are not finite); hatching where some start ends
   unconverged after n_max cycles (//), chattering (\\\\) or periodic (xx, outside M3's dark
   gray regions, which are periodic throughout);
B. the iterations to reach Sigma* as an image with contour lines between the counts, cells
   without a finite count coloured by status (limit, periodic, none, chatter);
C. beside them, Sigma_r* and Sigma_p* (``theory.asymptotic``) at sample points (numbered on
   the charts; default one per region, ``DEFAULT_POINTS``), drawn like Fig. 3C
   (``figures.map_segments``: gray = image protracting, black = retracting, dashed = not
   converged).

matplotlib is imported lazily (Agg backend).
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np

from legjax.plot.density import _edges
from legjax.theory import boundaries

# one point per region of each chart (Figs. 4A-6A), in the order of ``paper_regions``:
# M1 I-V, M2 I-III, M3 I-III
DEFAULT_POINTS = {
    1: [(0.3, -0.3), (0.9, -0.5), (0.85, -1.5), (0.9, -1.9), (0.3, -1.2)],
    2: [(0.5, 1.5), (0.7, 0.55), (0.5, 0.25)],
    3: [(0.9, 0.5), (0.3, 0.8), (0.15, 1.2)],
}
ROMAN = ("I", "II", "III", "IV", "V")
# light colours for the analysed regions, the paper's dark gray for M3's II and III
_REGION_COLORS = ("#cfe3f5", "#fde0b6", "#d4ecc9", "#f3cde3", "#e2dcf3")
_DARK_GRAY = ("0.50", "0.40")
_LIGHT_GRAY = "0.86"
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
        where = rf"{k}: $\bar v$={v:g}, $\alpha_{mech}$={a:g}" if sub == "r" else ""
        ax.set_title(f"{where}\n" + rf"$\Sigma^*_{sub}$ ({len(m)} pieces, {'/'.join(status)})",
                     fontsize=7, loc="left")  # fmt: skip
        ax.set_xlabel("start position x", fontsize=6)
        ax.set_ylabel(rf"$\Sigma^*_{sub}(x)$", fontsize=6, labelpad=1)


def _points(ds, points) -> list[tuple[float, float]]:
    if points is not None:
        return [(float(v), float(a)) for v, a in points]
    mech = int(ds.attrs.get("mechanism", 1))
    vb, al = ds["vbar"].values, ds["alpha"].values
    inside = [(v, a) for v, a in DEFAULT_POINTS.get(mech, [])
              if vb.min() <= v <= vb.max() and al.min() <= a <= al.max()]  # fmt: skip
    return inside or [(float(np.median(vb)), float(np.median(al)))]


def paper_regions(mechanism: int, vbar, alpha, *, iaep=1.0, ipep=-1.0, c=0.1):
    """Region index (0 = I, 1 = II, ...) of each (vbar, alpha) as the paper's text counts the
    regions, from its black boundaries (``legjax.theory.paper``), and the regions' names.

    M1 (Sect. 3, five regions of Sigma_r's form; the triple point at vbar = g = (sqrt5-1)/2):
    I above -D vbar and D(1-1/vbar); II between D(1-1/vbar) and -D/(vbar+1) (eq. 8's domain);
    III between -D/(vbar+1) and -D vbar; IV below -D vbar right of g; V below -D vbar left
    of g (the vertical ray vbar = g is the fifth ray from the triple point, found by the
    computation, ``docs/chart.md``). The text names only I and II; III-V are numbered here
    clockwise from II. M2 (Sect. 4): I above D(1-vbar), II down to D(1-vbar) - IAEP c, III
    below ("infinite sequences of boundaries in region III"). M3 (Sect. 5): I below 2 vbar,
    II up to 4 vbar/(vbar^2+1), III above. Broadcasts vbar against alpha; int array.
    """
    D = abs(iaep - ipep)
    v, a = np.broadcast_arrays(np.asarray(vbar, float), np.asarray(alpha, float))
    with np.errstate(divide="ignore", invalid="ignore"):
        if mechanism == 1:
            g = (np.sqrt(5.0) - 1) / 2
            above_dv = a > -D * v
            conds = [above_dv & ((v <= g) | (a > D * (1 - 1 / v))),
                     (v > g) & (a > -D / (v + 1)), (v > g) & above_dv, v > g]  # fmt: skip
            names = ["I", "II", "III", "IV", "V"]
        elif mechanism == 2:
            conds = [a >= D * (1 - v), a >= D * (1 - v) - iaep * c]
            names = ["I", "II", "III"]
        elif mechanism == 3:
            conds = [a < 2 * v, a < 4 * v / (v**2 + 1)]
            names = ["I", "II", "III"]
        else:
            raise ValueError(f"mechanism must be 1, 2 or 3, got {mechanism!r}")
    return np.select(conds, np.arange(len(conds)), len(conds)).astype(np.int64), names


def _region_color(mech: int, k: int):
    """The colour of region k: M3's II and III are the paper's dark gray (Fig. 6A)."""
    return _DARK_GRAY[k - 1] if mech == 3 and k >= 1 else _REGION_COLORS[k]


def _fine_grid(ve: np.ndarray, ae: np.ndarray, num: int = 500):
    """Cell centres of a ``num`` x ``num`` grid over the chart's extent (geometric in alpha
    where the chart's alpha axis is), on which the closed-form regions are drawn smoothly."""
    v = np.linspace(ve[0], ve[-1], num + 1)
    same_sign = ae[0] * ae[-1] > 0
    a = np.geomspace(ae[0], ae[-1], num + 1) if same_sign and len(ae) > 2 and not np.allclose(
        np.diff(ae), ae[1] - ae[0]) else np.linspace(ae[0], ae[-1], num + 1)  # fmt: skip
    return v, a, 0.5 * (v[1:] + v[:-1]), 0.5 * (a[1:] + a[:-1])


def _numeral_spots(regions: np.ndarray) -> dict[int, tuple[tuple[int, int], float]]:
    """Per region: the (vbar index, alpha index) deepest inside it (farthest from its edge and
    from the chart's frame), where its numeral is written, and that depth as a fraction of
    the grid (a thin band gets its numeral beside it, with an arrow)."""
    from scipy import ndimage

    spots = {}
    for k in np.unique(regions[regions >= 0]):
        mask = np.pad(regions == k, 1)  # the frame counts as an edge
        depth = ndimage.distance_transform_edt(mask)[1:-1, 1:-1]
        # of the nearly deepest cells (a band's whole middle line), the most central one
        ii, jj = np.nonzero(depth >= 0.9 * depth.max())
        m = int(np.argmin((ii - ii.mean()) ** 2 + (jj - jj.mean()) ** 2))
        at = (ii[m], jj[m])
        spots[int(k)] = (at, float(depth[at]) / min(regions.shape))
    return spots


class _Chart(NamedTuple):
    """What every panel of ``plot_chart`` needs, computed once (arrays (vbar, alpha))."""

    ds: object  # the chart Dataset, sorted by vbar and alpha
    mech: int
    vb: np.ndarray
    al: np.ndarray
    ve: np.ndarray  # cell edges in vbar
    regions: np.ndarray  # paper_regions index
    names: list
    curves: list  # legjax.theory.boundaries.Curve
    pts: list  # sample points [(vbar, alpha)]
    status: np.ndarray
    it: np.ndarray
    ms: np.ndarray


def _prepare(ds, points, derived: bool, n_iter: int, n_thin: int) -> _Chart:
    ds = ds.sortby("vbar").sortby("alpha")
    mech = int(ds.attrs.get("mechanism", 1))
    geom = {k: float(ds.attrs[k]) for k in ("iaep", "ipep", "c") if k in ds.attrs}
    vb, al = ds["vbar"].values.astype(float), ds["alpha"].values.astype(float)
    regions, names = paper_regions(mech, vb[:, None], al[None, :], **geom)
    t = ds.transpose("vbar", "alpha", ...)
    cl = list(boundaries.curves(mech, **geom, n_iter=n_iter, n_thin=n_thin, derived=derived))
    return _Chart(ds, mech, vb, al, _edges(vb), regions, names, cl, _points(ds, points),
                  t["status"].values, t["iterations"].values,
                  t["multiple_stepping"].values)  # fmt: skip


def _draw_regions(ax, ch: _Chart, ae, legend: dict) -> None:
    """Panel A's background: one colour per paper region (closed forms, drawn on a fine
    grid), the paper's not-analysed zones gray, the status hatching, the computed
    multiple-stepping outline and the regions' numerals."""
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    geom = {k: float(ch.ds.attrs[k]) for k in ("iaep", "ipep", "c") if k in ch.ds.attrs}
    fv, fa, cv, ca = _fine_grid(ch.ve, ae)
    fine, _ = paper_regions(ch.mech, cv[:, None], ca[None, :], **geom)
    cols = [_region_color(ch.mech, k) for k in range(len(ch.names))]
    ax.pcolormesh(fv, fa, fine.T, cmap=ListedColormap(cols), vmin=-0.5,
                  vmax=len(cols) - 0.5, shading="flat", rasterized=True)  # fmt: skip
    for k in sorted(int(k) for k in np.unique(fine)):
        legend[f"region {ch.names[k]}"] = Patch(facecolor=cols[k], edgecolor="0.3", lw=0.5)
    top = np.zeros(fine.shape, bool)
    if ch.mech == 2:  # Fig. 5A's light gray top: transient multiple stepping, not analysed
        top = boundaries.unanalysed(2, cv[:, None], ca[None, :], **geom)
        ax.pcolormesh(fv, fa, np.where(top, 1.0, np.nan).T, cmap=ListedColormap([_LIGHT_GRAY]),
                      shading="flat", rasterized=True)  # fmt: skip
        legend["multiple stepping, chatter (not analysed)"] = Patch(facecolor=_LIGHT_GRAY)
    two_d = len(ch.vb) > 1 and len(ch.al) > 1
    dark = (ch.regions >= 1) if ch.mech == 3 else np.zeros_like(ch.ms)
    for s, (hatch, what) in _HATCH.items():
        mask = (ch.status == s) & ~(dark if s == 2 else np.zeros_like(dark))
        if mask.any() and two_d:
            ax.contourf(ch.vb, ch.al, mask.T.astype(float), levels=[0.5, 1.5], colors="none",
                        hatches=[hatch], zorder=2)  # fmt: skip
            legend[what] = Patch(facecolor="none", edgecolor="0.25", hatch=hatch, lw=0)
    if ch.mech != 2 and ch.ms.any() and not ch.ms.all() and two_d:
        ax.contour(ch.vb, ch.al, ch.ms.T.astype(float), levels=[0.5], colors="C3",
                   linewidths=1.4, linestyles="--", zorder=8)  # fmt: skip
        legend["multiple stepping (computed)"] = plt.Line2D([], [], color="C3", ls="--")
    for k, ((i, j), depth) in _numeral_spots(np.where(top, -1, fine)).items():
        kw = dict(fontsize=15, fontweight="bold", family="serif", ha="center", va="center",
                  zorder=12, color="white" if ch.mech == 3 and k >= 1 else "k")  # fmt: skip
        if depth >= 0.03:
            ax.text(cv[i], ca[j], ch.names[k], **kw)
        else:  # a thin band (M2's II): the numeral beside it
            ax.annotate(ch.names[k], (cv[i], ca[j]), xytext=(22, 22), textcoords="offset points",
                        arrowprops=dict(arrowstyle="-", color="k", lw=0.8), **kw)  # fmt: skip


def _draw_labels(ax, ds) -> None:
    """The iterations/pieces labels of Figs. 4A / 5A, inside the regions."""
    for v, a, txt in _labels(ds):
        ax.text(v, a, txt, fontsize=6.5, ha="center", va="center", zorder=9,
                bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.6))  # fmt: skip


def _draw_iterations(fig, ax, ch: _Chart, ae, legend: dict) -> None:
    """Panel B: log-scaled iteration counts, white contours between the counts, the cells
    without a finite count coloured by status; the region and iteration boundaries."""
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    fin = np.where(ch.it >= 0, ch.it, np.nan).astype(float)
    top = max(2.0, float(np.nanmax(fin)) if np.isfinite(fin).any() else 2.0)
    mesh = ax.pcolormesh(ch.ve, ae, np.log1p(fin).T, cmap="viridis", vmin=0,
                         vmax=np.log1p(top), shading="flat", rasterized=True)  # fmt: skip
    for s, c in _STATUS_COLORS.items():
        mask = (ch.it < 0) & (ch.status == s)
        if mask.any():
            ax.pcolormesh(ch.ve, ae, np.where(mask, 1.0, np.nan).T, cmap=ListedColormap([c]),
                          shading="flat", rasterized=True)  # fmt: skip
            legend.setdefault(f"no finite count: {_STATUS_ABBR[s]}",
                              Patch(facecolor=c, edgecolor="none"))  # fmt: skip
    if len(ch.vb) > 1 and len(ch.al) > 1 and np.isfinite(fin).any():
        lv = np.arange(1, min(int(top), 40)) + 0.5
        ax.contour(ch.vb, ch.al, np.nan_to_num(fin, nan=-1).T, levels=lv, colors="w",
                   linewidths=0.5)  # fmt: skip
    _overlay(ax, ch.ds, [cv for cv in ch.curves if cv.family in ("iteration", "region")],
             legend=legend)  # fmt: skip
    cb = fig.colorbar(mesh, ax=ax, shrink=0.6, pad=0.01)
    ticks = [n for n in (0, 1, 2, 3, 5, 10, 20, 30, 60, 100, 200) if n <= top]
    cb.set_ticks(np.log1p(ticks))
    cb.set_ticklabels([str(n) for n in ticks])
    cb.set_label("iterations to reach $\\Sigma^*$", fontsize=8)
    ax.set_title("B  iterations to reach $\\Sigma^*$\n(white contours between counts)",
                 fontsize=9, loc="left")  # fmt: skip


def _frame(ax, ch: _Chart, ae) -> None:
    """Limits, the vbar label and the numbered sample points of panels A and B."""
    ax.set_xlim(ch.ve[0], ch.ve[-1])
    ax.set_ylim(ae[0], ae[-1])
    ax.set_xlabel(r"normalized speed $\bar v = |v_r|/v_p$")
    for k, (v, a) in enumerate(ch.pts, 1):
        ax.plot(v, a, "o", ms=9, mfc="white", mec="k", zorder=10)
        ax.text(v, a, str(k), fontsize=7, ha="center", va="center", zorder=11)


def _region_of(ch: _Chart, v: float, a: float) -> str:
    geom = {k: float(ch.ds.attrs[k]) for k in ("iaep", "ipep", "c") if k in ch.ds.attrs}
    return ch.names[int(paper_regions(ch.mech, v, a, **geom)[0][()])]


def plot_chart(ds, out, *, points=None, derived: bool = True, n_iter: int = 8,
               n_thin: int = 5) -> Path:  # fmt: skip
    """Draw chart Dataset ``ds`` (panels A-C of the module docstring) to the PNG ``out``.

    points: [(vbar, alpha), ...] where Sigma_r* and Sigma_p* are drawn (default: one per
    region, ``DEFAULT_POINTS``, those inside the chart). derived: also draw the exact
    counterparts of misprinted boundaries (red dotted). n_iter / n_thin: how many curves of
    the infinite thick / thin gray families. Returns the Path written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ch = _prepare(ds, points, derived, n_iter, n_thin)
    nrows = max(len(ch.pts), 2)
    with plt.rc_context({"hatch.color": "0.25", "hatch.linewidth": 0.6}):
        fig = plt.figure(figsize=(17.0, max(7.8, 1.7 * nrows + 1.8)), layout="constrained")
        gs = fig.add_gridspec(nrows, 4, width_ratios=[3.0, 3.0, 1.05, 1.05])
        ax_a = fig.add_subplot(gs[:, 0])
        ax_b = fig.add_subplot(gs[:, 1], sharex=ax_a, sharey=ax_a)
        ae = _scale(ax_a, ch.al)
        legend: dict = {}
        _draw_regions(ax_a, ch, ae, legend)
        _overlay(ax_a, ch.ds, ch.curves, legend=legend)
        _draw_labels(ax_a, ch.ds)
        ax_a.set_title(f"A  M{ch.mech}: regions {ch.names[0]}-{ch.names[-1]} of the paper "
                       "(black boundaries)\nlabels: iterations / pieces of $\\Sigma_r^*$",
                       fontsize=9, loc="left")  # fmt: skip
        _draw_iterations(fig, ax_b, ch, ae, legend)
        for ax in (ax_a, ax_b):
            _frame(ax, ch, ae)
        ax_a.set_ylabel(rf"coupling strength $\alpha_{ch.mech}$ (position units)")
        for k, (v, a) in enumerate(ch.pts, 1):
            _maps_panel(fig.add_subplot(gs[k - 1, 2]), fig.add_subplot(gs[k - 1, 3]), ch.ds,
                        f"{k} ({_region_of(ch, v, a)})", v, a)  # fmt: skip
        fig.legend(list(legend.values()), list(legend), loc="outside lower center",
                   ncol=min(6, max(1, len(legend))), fontsize=7.5, frameon=False)  # fmt: skip
        fig.suptitle(f"Parameter chart of M{ch.mech} ({len(ch.vb)} x {len(ch.al)}, nx = "
                     f"{ch.ds.attrs.get('nx', '?')}, n_max = {ch.ds.attrs.get('n_max', '?')})",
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
        ax.set_xlabel(r"normalized speed $\bar v = |v_r|/v_p$")
        ax.set_ylabel(rf"coupling strength $\alpha_{mech}$ (position units)")
    fig.colorbar(mesh, ax=axes[0, -1], label="phase compression (fraction of starts)")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
