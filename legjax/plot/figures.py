"""The paper's theory figures for any parameters: Fig. 3 A-E (sect. 3) from ``legjax.theory``.

Numbers first, pictures second: ``fig3_data`` gathers every panel's arrays from the exact
return maps (no simulation, nothing read off a grid except the curve of panel D), ``fig3``
draws them. matplotlib is imported lazily (Agg backend) so ``import legjax`` stays light.

Colors follow the paper: a map is gray where the image protracts (v_p) and black where it
retracts (v_r). The trajectories of panel A start at the breakpoints of Sigma ("the
trajectories shown in (A) correspond to the endpoints of the segments of Sigma_r") and share
the color of the piece of Sigma they start on (right-continuous: a breakpoint belongs to the
piece on its right, IAEP to the last piece).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from pathlib import Path

import numpy as np

from legjax import theory
from legjax.theory.cycle import Geometry

BIN_WIDTH = 0.0075  # the paper's bin width for p(phi*)
_SUB = {"retraction": "r", "protraction": "p"}
_GRAY, _BLACK = "0.62", "0.0"  # image protracting / retracting (paper's gray / black)


def trajectory_starts(mechanism, vbar, alpha, start: str = "retraction", **geom) -> np.ndarray:
    """(pieces + 1,) float: initial positions of panel A, the breakpoints of Sigma
    (``theory.first_return(...).breakpoints``, IPEP first and IAEP last)."""
    return theory.first_return(mechanism, vbar, alpha, start, **geom).breakpoints


def map_segments(pm: theory.PiecewiseMap) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pieces of a colored map as line segments, for panels B and C.

    Returns ``xy`` (k, 2, 2): ((lo, f(lo)), (hi, f(hi))) with ``f = slope * x + intercept``
    of each piece; ``protracting`` (k,) bool (gray where True); ``converged`` (k,) bool
    (False for ``Asymptotic`` pieces whose status is "periodic" or "none"; always True for an
    iterate such as Sigma, whose status carries no convergence). Pieces without a
    finite slope (``max_pieces`` overflow) are left out.
    """
    rows, prot, conv = [], [], []
    for p in pm.pieces:
        s, b = float(p.slope), float(p.intercept)
        if not (math.isfinite(s) and math.isfinite(b)):
            continue
        lo, hi = float(p.lo), float(p.hi)
        rows.append(((lo, s * lo + b), (hi, s * hi + b)))
        prot.append(bool(p.protracting))
        conv.append(p.status in ("finite", "limit") or pm.n is not None)
    return np.array(rows, float).reshape(-1, 2, 2), np.array(prot, bool), np.array(conv, bool)


def phi_star_curve(asym: theory.Asymptotic, n: int = 4001) -> tuple[np.ndarray, np.ndarray]:
    """phi*(x) on a fine grid over [IPEP, IAEP] (plus every breakpoint), for panel D.

    Returns (x, phi), both (m,), with a NaN row inserted wherever the curve jumps (a change
    of piece, or the wrap of phase at 1), so that a plotted line breaks there; phi is NaN
    already where phi* is undefined. A step is a jump when it exceeds 8 grid steps at the
    steepest slope of phi* (slopes are exact per piece: onset time affine in x over T1).
    """
    g = asym.geometry
    lo, hi = sorted((float(g.ipep), float(g.iaep)))
    x = np.union1d(np.linspace(lo, hi, n), asym.breakpoints)
    phi = asym.phi_star(x)
    T1 = float(g.T1)
    slopes = [abs(float(p.onset_time.b)) / T1 for p in asym.pieces if p.onset_time is not None]
    tol = 8 * max(slopes, default=0.0) * (hi - lo) / (n - 1) + 1e-9
    jump = np.flatnonzero(np.abs(np.diff(phi)) > tol)  # NaN steps compare False: kept as NaN
    return np.insert(x, jump + 1, np.nan), np.insert(phi, jump + 1, np.nan)


@dataclasses.dataclass(frozen=True)
class Fig3Data:
    """Everything Fig. 3 draws, as arrays (positions in config units, phases in [0, 1)).

    x0: (k,) initial positions of panel A (the breakpoints of ``sigma``); piece: (k,) index of
    the piece of ``sigma`` each starts on; trajectories: k dicts of ``theory.trajectory``
    (two cycles). sigma / sigma_star: Sigma and Sigma* (``theory.first_return`` /
    ``theory.asymptotic``). phi_x, phi: panel D's curve (``phi_star_curve``). edges, hist:
    panel E's bins (``reduce.bin_edges``) and ``Density.binned(BIN_WIDTH)``; density: the
    exact ``theory.Density`` (atoms, undefined mass).
    """

    mechanism: tuple[int, ...]
    alpha: tuple[float, ...]
    vbar: float
    start: str
    geometry: Geometry
    x0: np.ndarray
    piece: np.ndarray
    trajectories: list[dict[str, np.ndarray]]
    sigma: theory.PiecewiseMap
    sigma_star: theory.Asymptotic
    phi_x: np.ndarray
    phi: np.ndarray
    density: theory.Density
    edges: np.ndarray
    hist: np.ndarray


def _as_tuple(v) -> tuple:
    return tuple(v) if isinstance(v, tuple | list) else (v,)


def fig3_data(mechanism, vbar, alpha, start: str = "retraction", **geom) -> Fig3Data:
    """Compute the panels of Fig. 3 for ``mechanism`` (1, 2, 3 or a tuple) with strengths
    ``alpha`` (number or matching tuple) at normalized speed ``vbar``, start color ``start``.
    Geometry keywords (iaep, ipep, c, vp) go to ``legjax.theory``. Raises ValueError on bad
    parameters (``theory.geometry``'s checks, plus finiteness)."""
    from legjax.cube.reduce import bin_edges

    for name, v in (("vbar", vbar), *(("alpha", a) for a in _as_tuple(alpha))):
        if not isinstance(v, numbers.Real) or not math.isfinite(v):
            raise ValueError(f"{name} must be a finite number, got {v!r}")
    sigma = theory.first_return(mechanism, vbar, alpha, start, **geom)
    x0 = sigma.breakpoints
    trajs = [theory.trajectory(mechanism, vbar, alpha, start, float(x), 2, **geom) for x in x0]
    asym = theory.asymptotic(mechanism, vbar, alpha, start, **geom)
    dens = asym.density()
    phi_x, phi = phi_star_curve(asym)
    return Fig3Data(
        _as_tuple(mechanism), tuple(float(a) for a in _as_tuple(alpha)), float(vbar), start,
        sigma.geometry, x0, sigma.index(x0), trajs, sigma, asym, phi_x, phi, dens,
        bin_edges(BIN_WIDTH), dens.binned(BIN_WIDTH),
    )  # fmt: skip


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _label(d: Fig3Data) -> str:
    mech = "+".join(f"M{m}" for m in d.mechanism)
    al = ", ".join(rf"$\alpha_{m}$ = {a:g}" for m, a in zip(d.mechanism, d.alpha, strict=True))
    return rf"{mech}: $\bar v$ = {d.vbar:g}, {al}, {d.start} starts"


def _panel_a(ax, d: Fig3Data, colors) -> None:
    g = d.geometry
    T1, Tp, iaep, ipep = float(g.T1), float(g.Tp), float(g.iaep), float(g.ipep)
    for k in range(2):  # L1 protracting (M1 acts then; M2 and M3 act once it ends)
        ax.axvspan(k * T1, k * T1 + Tp, color="0.93", lw=0, zorder=0)
    ax.axvline(T1, color="0.5", lw=0.6, ls=":")
    tr0 = d.trajectories[0]
    ax.plot(tr0["pep_t"], tr0["pep"], color="k", lw=1.8, label=r"PEP$_2(t)$", zorder=3)
    ax.axhline(iaep, color="k", lw=1.0, ls="--", label="IAEP", zorder=3)
    ax.axhline(ipep, color="0.55", lw=0.6, ls=":", zorder=1)
    few = len(d.x0) <= 12
    for i, (x0, tr) in enumerate(zip(d.x0, d.trajectories, strict=True)):
        last = i == len(d.x0) - 1 and i > 0 and d.piece[i] == d.piece[i - 1]
        seq = " ".join(d.sigma.pieces[d.piece[i]].sequence[0])
        lab = f"$x_0$ = {round(float(x0), 3) + 0.0:.3f}  [{seq}]" if few else None  # no "-0.000"
        ax.plot(tr["t"], tr["x"], color=colors[d.piece[i]], lw=1.2, ls="--" if last else "-",
                label=lab, zorder=4)  # fmt: skip
        ax.plot(tr["t"][0], tr["x"][0], "o", color=colors[d.piece[i]], ms=3.5, zorder=5)
    ax.set_xlim(0, 2 * T1)
    y = [*tr0["pep"], iaep, ipep, *(v for tr in d.trajectories for v in tr["x"])]
    span = max(y) - min(y)
    ax.set_ylim(min(y) - 0.04 * span, max(y) + 0.13 * span)  # headroom for the cycle labels
    ax.set_xlabel("t (from the onset of protraction in L1)")
    ax.set_ylabel(r"$x_2$")
    for k in range(2):
        ax.text((k + 0.5) * T1, 0.98, f"L1 cycle {k + 1}", transform=ax.get_xaxis_transform(),
                ha="center", va="top", fontsize=8, color="0.35")  # fmt: skip
    ncol = 1 if len(d.x0) <= 6 else 2
    ax.legend(loc="center left", bbox_to_anchor=(1.005, 0.5), fontsize=7, frameon=False,
              ncol=ncol, title="start [sequence of its piece]", title_fontsize=7)  # fmt: skip
    s = _SUB[d.start]
    ax.set_title(rf"A  L2 over two cycles of L1 from the breakpoints of $\Sigma_{s}$"
                 "  (shaded: L1 protracting)", fontsize=9, loc="left")  # fmt: skip


def _panel_map(ax, d: Fig3Data, pm, title, colors=None) -> None:
    g = d.geometry
    lo, hi = sorted((float(g.ipep), float(g.iaep)))
    xy, prot, conv = map_segments(pm)
    ys = xy[:, :, 1]
    a = min(lo, float(np.min(ys)) if ys.size else lo)
    b = max(hi, float(np.max(ys)) if ys.size else hi)
    pad = 0.02 * (b - a)
    ax.plot([a - pad, b + pad], [a - pad, b + pad], color="0.75", lw=0.6, ls="--", zorder=1)
    if a < lo or b > hi:  # images outside the range of motion: show where it ends
        from matplotlib.patches import Rectangle

        ax.add_patch(Rectangle((lo, lo), hi - lo, hi - lo, fill=False, ec="0.7", lw=0.6, ls=":"))
    for seg, pr, cv in zip(xy, prot, conv, strict=True):
        ax.plot(seg[:, 0], seg[:, 1], color=_GRAY if pr else _BLACK, lw=2.0,
                ls="-" if cv else (0, (2, 1.5)), solid_capstyle="butt", zorder=3)  # fmt: skip
    if colors is not None:  # which piece each trajectory of A starts on
        y0 = a - pad
        for i, p in enumerate(pm.pieces):
            ax.plot([float(p.lo), float(p.hi)], [y0, y0], color=colors[i], lw=4,
                    solid_capstyle="butt", zorder=4, clip_on=False)  # fmt: skip
    ax.set_xlim(a - pad, b + pad)
    ax.set_ylim(a - pad, b + pad)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel(r"$x$")
    ax.set_title(title, fontsize=9, loc="left")


def _panel_d(ax, d: Fig3Data) -> None:
    g = d.geometry
    lo, hi = sorted((float(g.ipep), float(g.iaep)))
    ax.plot(d.phi_x, d.phi, color="k", lw=1.4)
    ax.set_xlim(lo, hi)
    ax.set_ylim(0, 1)
    ax.set_xlabel(r"$x$")
    s = _SUB[d.start]
    ax.set_ylabel(rf"$\phi^*_{s}(x)$")
    ax.set_title(rf"D  $\phi^*_{s}$", fontsize=9, loc="left")
    if np.all(np.isnan(d.phi)):
        ax.text(0.5, 0.5, r"$\phi^*$ undefined" "\neverywhere", ha="center", va="center",
                transform=ax.transAxes, fontsize=8, color="0.4")  # fmt: skip


def _panel_e(ax, strip, d: Fig3Data) -> None:
    edges, hist = d.edges, d.hist
    atoms = d.density.atoms
    at = np.searchsorted(edges, atoms[:, 0], side="right") - 1  # the bins holding the atoms
    atom_bins = set(np.minimum(at, len(hist) - 1).tolist())
    rest = np.delete(hist, sorted(atom_bins)) if atom_bins else hist
    top = float(rest.max()) if rest.size and rest.max() > 0 else float(hist.max() or 1.0)
    ax.stairs(hist, edges, orientation="horizontal", fill=True, color="0.55", lw=0)
    ax.stairs(hist, edges, orientation="horizontal", color="k", lw=0.5)
    xmax = 1.15 * top
    ax.set_xlim(0, xmax)
    for phi, m in atoms:  # a point mass: its bin runs off the scale of the continuous part
        ax.annotate(f"atom, mass {m:.2f}", (xmax, phi), xytext=(-2, 1.5),
                    textcoords="offset points", ha="right", va="bottom", fontsize=7,
                    color="C3")  # fmt: skip
        ax.plot([0, xmax], [phi, phi], color="C3", lw=0.8, clip_on=False)
    ax.set_ylim(0, 1)
    ax.set_xlabel(r"p($\phi^*$)")
    ax.tick_params(labelleft=False)
    s = _SUB[d.start]
    ax.set_title(rf"E  p($\phi^*_{s}$)", fontsize=9, loc="left")
    if d.density.undefined > 1e-12:
        note = f"undefined: {d.density.undefined:.0%}\nof start positions"
        ax.text(0.97, 0.02, note, ha="right", va="bottom", transform=ax.transAxes, fontsize=7,
                color="0.3")  # fmt: skip
    strip.imshow(hist[:, None], origin="lower", aspect="auto", cmap="gray", vmin=0, vmax=top,
                 extent=(0, 1, edges[0], edges[-1]), interpolation="nearest")  # fmt: skip
    for phi, _ in atoms:
        strip.plot([1.0], [phi], marker="<", color="C3", ms=5, clip_on=False)
    strip.set_ylim(0, 1)
    strip.set_xticks([])
    strip.tick_params(labelleft=False)


def fig3(mechanism, vbar, alpha, start: str = "retraction", out=None, **geom):
    """Draw Fig. 3 A-E of the paper for any mechanism and parameters (``fig3_data``).

    A: L2 over two cycles of L1 from each breakpoint of Sigma, with PEP_2(t) and IAEP.
    B: Sigma (the first return map of ``start``); C: Sigma*; gray = image protracting, black
    = retracting, dashed = not converged (periodic or capped, see ``theory.Piece``). D:
    phi*(x). E: p(phi*) binned at 0.0075, sideways, and as a grey-scale strip (brighter =
    denser; the scale saturates at the densest non-atom bin, atoms are marked in red).

    Returns the saved PNG's Path when ``out`` is given, else the matplotlib Figure.
    """
    d = fig3_data(mechanism, vbar, alpha, start, **geom)
    plt = _pyplot()
    fig = plt.figure(figsize=(12.0, 7.6), layout="constrained")
    # two subfigures: A's legend (outside, on the right) then does not narrow B-E
    top, bottom = fig.subfigures(2, 1, height_ratios=[1.0, 1.1])
    ax_a = top.add_subplot()
    gs = bottom.add_gridspec(1, 5, width_ratios=[1, 1, 1, 0.62, 0.08])
    ax_b, ax_c, ax_d = (bottom.add_subplot(gs[0, i]) for i in range(3))
    ax_e = bottom.add_subplot(gs[0, 3], sharey=ax_d)
    ax_s = bottom.add_subplot(gs[0, 4], sharey=ax_d)
    n = len(d.sigma)
    if n <= 9:  # distinct hues; tab10's gray is left out (gray means "protracting" in B, C)
        colors = [plt.get_cmap("tab10")(i) for i in (0, 1, 2, 3, 4, 5, 6, 8, 9)[:n]]
    else:
        colors = [plt.get_cmap("viridis")(v) for v in np.linspace(0.0, 0.9, n)]
    s = _SUB[start]
    _panel_a(ax_a, d, colors)
    _panel_map(ax_b, d, d.sigma, rf"B  $\Sigma_{s}$ (bar: pieces, colors as in A)", colors)
    ax_b.set_ylabel(rf"$\Sigma_{s}(x)$")
    _panel_map(ax_c, d, d.sigma_star, rf"C  $\Sigma^*_{s}$")
    ax_c.set_ylabel(rf"$\Sigma^*_{s}(x)$")
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], color=_GRAY, lw=2, label=r"image protracting ($v_p$)"),
               Line2D([], [], color=_BLACK, lw=2, label=r"image retracting ($v_r$)")]  # fmt: skip
    _, _, conv = map_segments(d.sigma_star)
    if not conv.all():
        handles.append(Line2D([], [], color="k", lw=2, ls=(0, (2, 1.5)),
                              label="not converged (periodic / capped)"))  # fmt: skip
    bottom.legend(handles=handles, loc="outside lower center", ncol=len(handles), fontsize=7.5,
                  frameon=False)  # fmt: skip
    _panel_d(ax_d, d)
    _panel_e(ax_e, ax_s, d)
    fig.suptitle(f"Fig. 3 (theory)  {_label(d)}", fontsize=10)
    if out is None:
        return fig
    out = Path(out)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out, dpi=130)
    finally:  # also on a failed save (unknown format, no permission): no figure left open
        plt.close(fig)
    return out
