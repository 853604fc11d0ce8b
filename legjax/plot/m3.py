"""Figures of M3's regions II/III dynamics (``legjax.theory.m3dyn``): bifurcation diagrams
with exponents and rotation numbers, and the iterates of Fig. 6A's "apparently chaotic" sample."""

from __future__ import annotations

import numpy as np

from legjax import theory
from legjax.theory.m3dyn import MECH, crossings, region


def plot_bifurcation(ds, out) -> None:
    """States vs the swept parameter (top; black: retracting L2, gray: protracting), the
    Lyapunov exponent and the rotation number beneath (one dot per initial condition), shared
    x; dashed vertical lines where the parameter crosses the Fig. 6A curves."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    param = ds.attrs["param"]
    if param == "both":
        raise ValueError("plot_bifurcation needs a one-parameter sweep")
    p = ds[param].values
    fig, ax = plt.subplots(3, 1, sharex=True, figsize=(8, 9),
                           gridspec_kw=dict(height_ratios=[3, 1.2, 1.2]))  # fmt: skip
    xx = np.broadcast_to(p[:, None, None], ds.x.shape)
    pr = ds.protracting.values
    for col, sel in (("k", ~pr), ("0.6", pr)):
        ax[0].plot(xx[sel], ds.x.values[sel], ",", color=col, alpha=0.5, rasterized=True)
    ax[0].set_ylabel("L2 position at L1 onsets (x)")
    lam = ds.lyapunov.values
    pp = np.broadcast_to(p[:, None], lam.shape)
    fin = np.isfinite(lam)
    ax[1].plot(pp[fin], lam[fin], ".", ms=2, color="C0")
    ax[1].axhline(0, color="k", lw=0.5)
    ax[1].set_ylabel("Lyapunov exp.")
    ax[2].plot(pp, ds.rotation.values, ".", ms=2, color="C3")
    ax[2].set_ylabel("L2 onsets / L1 cycle")
    ax[2].set_xlabel({"vbar": r"$\bar v$", "alpha3": r"$\alpha_3$"}[param])
    fixed = "alpha3" if param == "vbar" else "vbar"
    ax[0].set_title(f"M3, {fixed} = {float(ds[fixed].values[0]):g}: asymptotic states")
    for val, name in crossings(ds):
        for a_ in ax:
            a_.axvline(val, color="C2", ls="--", lw=0.8)
        ax[0].text(val, 0.02, f" {name}", color="C2", fontsize=7, va="bottom", rotation=90,
                   transform=ax[0].get_xaxis_transform())  # fmt: skip
    fig.tight_layout()
    fig.savefig(out, dpi=150)
    plt.close(fig)


def plot_example_iterates(vbar, alpha3, out, ns=(1, 10, 15, 20), **geom) -> None:
    """Sigma_r^n for n in ``ns`` (the paper's Sigma_r, Sigma_r^10, ^15, ^20 of Fig. 6A's
    "apparently chaotic" sample) from ``theory.iterate`` (start = retraction, colors
    interleaved exactly): one segment per piece, black where the image is retracting, gray
    where it is protracting, and the diagonal."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(1, len(ns), figsize=(3 * len(ns), 3.2))
    for ax, n in zip(np.atleast_1d(axs), ns, strict=True):
        m = theory.iterate(MECH, vbar, alpha3, "retraction", n, **geom)
        e = m.breakpoints
        for i, pc in enumerate(m.pieces):
            xs = np.array([e[i], e[i + 1]])
            ax.plot(xs, float(pc.slope) * xs + float(pc.intercept),
                    color="0.6" if pc.protracting else "k", lw=1)  # fmt: skip
        ax.plot([e[0], e[-1]], [e[0], e[-1]], ":", color="0.5", lw=0.6)
        ax.set_xlim(e[0], e[-1])
        ax.set_ylim(e[0], e[-1])
        ax.set_aspect("equal")
        ax.set_xlabel("start position x")
        ax.set_ylabel(rf"$\Sigma_r^{{{n}}}(x)$" if n > 1 else r"$\Sigma_r(x)$")
        ax.set_title(rf"$\Sigma_r^{{{n}}}$ ({len(m)} pieces)" if n > 1 else r"$\Sigma_r$")
    fig.suptitle(
        'Fig. 6A\'s "apparently chaotic" sample: '
        rf"M3, $\bar v$ = {vbar:g}, $\alpha_3$ = {alpha3:g} (region {region(vbar, alpha3)})"
    )
    fig.tight_layout()
    fig.savefig(out, dpi=150)
    plt.close(fig)


def two_cycle(vbar, alpha3, n: int = 8, **geom) -> list[tuple[float, bool]]:
    """The first ``n`` states (x, protracting) of L2 at L1's protraction onsets from the
    asymptotic state of Sigma_r* at x = 0 (``theory.asymptotic``), each next state from the
    first-return map of its own start family: the orbit the two-cycle sample repeats."""
    y, p = theory.asymptotic(MECH, vbar, alpha3, "retraction", **geom)(np.array([0.0]))
    states = [(float(y[0]), bool(p[0]))]
    for _ in range(n - 1):
        x, prot = states[-1]
        m = theory.first_return(MECH, vbar, alpha3, "protraction" if prot else "retraction",
                                **geom)  # fmt: skip
        x1, p1 = m(np.array([x]))
        states.append((float(x1[0]), bool(p1[0])))
    return states


def plot_two_cycle(vbar, alpha3, out, **geom) -> None:
    """Fig. 6A's two-cycle sample, drawn so that it reads as a cycle: left, Sigma_r (black)
    and Sigma_p (gray) with the cobweb of the orbit (``two_cycle``) between them, its points
    marked; right, the orbit's positions against the cycle number, alternating between a
    retracting and a protracting state."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from legjax.plot.figures import map_segments

    states = two_cycle(vbar, alpha3, **geom)
    lo, hi = sorted((geom.get("ipep", -1.0), geom.get("iaep", 1.0)))
    fig, (ax, ax_n) = plt.subplots(1, 2, figsize=(8.4, 3.8), constrained_layout=True)
    for start, col, name in (("retraction", "k", r"$\Sigma_r$"), ("protraction", "0.6",
                                                                    r"$\Sigma_p$")):  # fmt: skip
        xy, _, _ = map_segments(theory.first_return(MECH, vbar, alpha3, start, **geom))
        for k, seg in enumerate(xy):
            ax.plot(seg[:, 0], seg[:, 1], color=col, lw=1.2, label=name if k == 0 else None)
    ax.plot([lo, hi], [lo, hi], ":", color="0.5", lw=0.6)
    xs = [s[0] for s in states]
    web_x = np.repeat(xs, 2)[1:-1]
    web_y = np.repeat(xs, 2)[2:]
    ax.plot(np.r_[xs[0], web_x], np.r_[xs[0], web_y], color="tab:red", lw=0.9,
            label="orbit (cobweb)")  # fmt: skip
    ax.plot(xs[:2], xs[1:3], "o", color="tab:red", ms=5)
    ax.set(xlim=(lo, hi), ylim=(lo, hi), aspect="equal")
    ax.set_xlabel("L2 position x at an L1 protraction onset")
    ax.set_ylabel("x at the next onset")
    ax.legend(fontsize=7, loc="lower right")
    ax.set_title("first-return maps and the orbit", fontsize=9)
    n = np.arange(len(states))
    prot = np.array([s[1] for s in states])
    ax_n.plot(n, xs, color="0.7", lw=0.8)
    ax_n.plot(n[~prot], np.array(xs)[~prot], "o", color="k", label="retracting")
    ax_n.plot(n[prot], np.array(xs)[prot], "o", color="0.6", label="protracting")
    ax_n.set_xlabel("L1 cycle n")
    ax_n.set_ylabel("L2 position x (position units)")
    ax_n.set_ylim(lo, hi)
    ax_n.legend(fontsize=7)
    ax_n.set_title(f"period 2: x = {xs[0]:.3f} and {xs[1]:.3f} alternate", fontsize=9)
    fig.suptitle(rf"Fig. 6A two-cycle sample: M3, $\bar v$ = {vbar:g}, $\alpha_3$ = {alpha3:g} "
                 f"(region {region(vbar, alpha3)})", fontsize=10)  # fmt: skip
    fig.savefig(out, dpi=130)
    plt.close(fig)
