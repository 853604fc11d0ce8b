"""Dynamics of mechanism 3 in regions II and III (sect. 5, Fig. 6A): orbits of the exact
first-return map, Lyapunov exponents, rotation numbers, periods and bifurcation diagrams.

The paper leaves regions II and III alone ("complex behavior can occur, including limit cycles
and dynamics that are apparently chaotic"). Here the claim is tested on the exact maps of
``legjax.theory``: Sigma_r and Sigma_p (one cycle of L1 from a retracting / protracting L2)
are piecewise affine, and the color of each image (``Piece.protracting``) decides which of the
two applies in the next cycle, exactly as ``theory.iterate`` composes them (``_walk``: each
cycle starts from the state and color the previous one reached). Both maps are tabulated once
per parameter point in float64 (inner breakpoints, slopes, intercepts, image colors, onsets of
L2 per cycle) and an orbit is the sequence ``x <- slope[i] x + intercept[i]`` with ``i`` the
piece containing ``x`` (right-continuous, like ``PiecewiseMap.index``) in the table of the
current color. Batches of orbits (parameter points x initial conditions) run as numpy arrays.

Because the map is affine on each piece, the derivative along an orbit is the product of the
slopes of the pieces it visits, so the Lyapunov exponent over N cycles is exactly the mean of
``log|slope|`` over those cycles (no finite differences, no renormalisation). A flat piece
(slope 0, superstable) makes it ``-inf``, reported as such. With every |slope| <= 1 the
exponent cannot be positive; M3's maps have pieces with |slope| > 1 in regions II and III, so
a positive exponent is possible there and is measured, not assumed.

Regions (``region``): "I" below both Fig. 6A curves 2 vbar and 4 vbar/(vbar^2 + 1), "II"
between them, "III" above both (``legjax.theory.paper.m3_region_boundaries``). The paper labels the
regions on its chart only; this numbering by increasing alpha3 is legjax's reading (for
vbar < 1, region I is alpha3 < 2 vbar, which is where Fig. 6B2/C2 are defined).

Numerics: float64 orbits of an expanding map are pseudo-orbits (rounding errors grow like the
exponent); the statistics (exponent, rotation number) are those of the float orbit, which is
the standard reading. States are clipped to [IPEP, IAEP] after each cycle (a rounding
excursion of an ulp outside the interval would otherwise leave the tables).
"""

from __future__ import annotations

import dataclasses
import math
from fractions import Fraction

import numpy as np

from legjax import theory
from legjax.theory import paper

MECH = 3
P_MAX = 1000  # default longest period searched by ``periodic_orbit``
TOL = 1e-9  # default "same state" tolerance of the period search


# ---- tables of the exact maps ------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Tables:
    """Sigma_r (row 0) and Sigma_p (row 1) of a batch of parameter points, padded to P pieces.

    cuts: (B, 2, P - 1) inner breakpoints (+inf padding); piece index = number of cuts <= x.
    slope, intercept: (B, 2, P) float64; color: (B, 2, P) bool, True = image protracting;
    onsets: (B, 2, P) int, protraction onsets of L2 in the cycle; chatter: (B, 2, P) bool,
    the cycle had a chatter onset or ran out of events; lo, hi: (B,) the interval.
    """

    cuts: np.ndarray
    slope: np.ndarray
    intercept: np.ndarray
    color: np.ndarray
    onsets: np.ndarray
    chatter: np.ndarray
    lo: np.ndarray
    hi: np.ndarray

    @classmethod
    def from_arrays(cls, breakpoints, slopes, intercepts, colors, onsets=None,
                    chatter=None) -> Tables:  # fmt: skip
        """Tables of B maps from padded arrays (B, 2, P + 1) breakpoints (+inf after the
        last one, IAEP) and (B, 2, P) slopes, intercepts, colors, onsets, chatter; lower
        ranks are broadcast (a single (n + 1,) / (n,) map serves both colors)."""
        s = np.asarray(slopes, float)
        B, P = (s.shape[0] if s.ndim == 3 else 1), s.shape[-1]

        def full(v, dtype):
            v = np.zeros(P) if v is None else v
            return np.broadcast_to(np.asarray(v, dtype), (B, 2, P)).copy()

        e = np.broadcast_to(np.asarray(breakpoints, float), (B, 2, P + 1))
        hi = np.max(np.where(np.isfinite(e[:, 0]), e[:, 0], -np.inf), axis=1)
        inner = e[..., 1:-1] if P > 1 else np.full((B, 2, 1), np.inf)
        cuts = np.where(inner < hi[:, None, None], inner, np.inf)
        return cls(cuts, full(s, float), full(intercepts, float), full(colors, bool),
                   full(onsets, np.int64), full(chatter, bool), e[:, 0, 0].copy(), hi)  # fmt: skip

    @classmethod
    def from_maps(cls, pairs) -> Tables:
        """From a sequence of (Sigma_r, Sigma_p) ``theory.PiecewiseMap`` pairs."""
        P = max(len(m) for pair in pairs for m in pair)
        B = len(pairs)
        e = np.full((B, 2, P + 1), np.inf)
        arr = {k: np.zeros((B, 2, P)) for k in ("s", "b", "c", "o", "h")}
        for i, pair in enumerate(pairs):
            for c, m in enumerate(pair):
                n = len(m)
                e[i, c, : n + 1] = m.breakpoints
                arr["s"][i, c, :n] = m.slopes
                arr["b"][i, c, :n] = m.intercepts
                arr["c"][i, c, :n] = m.colors
                arr["o"][i, c, :n] = [p.onsets for p in m.pieces]
                arr["h"][i, c, :n] = [p.chatter or "chatter" in p.sequence[-1] for p in m.pieces]
        return cls.from_arrays(e, arr["s"], arr["b"], arr["c"], arr["o"], arr["h"])

    def take(self, idx) -> Tables:
        return Tables(*(getattr(self, f.name)[idx] for f in dataclasses.fields(self)))


def maps(vbar, alpha3, **geom) -> tuple[theory.PiecewiseMap, theory.PiecewiseMap]:
    """(Sigma_r, Sigma_p) of M3 at (vbar, alpha3): ``theory.first_return`` of both starts."""
    return tuple(theory.first_return(MECH, vbar, alpha3, s, **geom) for s in theory.STARTS)


def tables(vbar, alpha3, **geom) -> Tables:
    """``Tables`` of the points ``np.broadcast(vbar, alpha3)`` (flattened)."""
    v, a = np.broadcast_arrays(np.asarray(vbar, float), np.asarray(alpha3, float))
    return Tables.from_maps(
        [maps(float(x), float(y), **geom) for x, y in zip(v.ravel(), a.ravel(), strict=True)]
    )


def region(vbar, alpha3) -> str:
    """ "I", "II" or "III": below both Fig. 6A curves, between them, above both (module doc)."""
    b = sorted(paper.m3_region_boundaries(float(vbar)).values())
    return "I" if alpha3 < b[0] else ("II" if alpha3 < b[1] else "III")


# ---- batched iteration -------------------------------------------------------------------


def _step(t: Tables, x, prot):
    """One cycle for every row: (x1, prot1, slope, onsets)."""
    rows = np.arange(x.shape[0])
    c = prot.astype(np.intp)
    i = np.sum(x[:, None] >= t.cuts[rows, c], axis=1)
    s = t.slope[rows, c, i]
    x1 = np.clip(s * x + t.intercept[rows, c, i], t.lo, t.hi)
    return x1, t.color[rows, c, i], s, t.onsets[rows, c, i], t.chatter[rows, c, i]


def _start_color(start, B) -> np.ndarray:
    if isinstance(start, str):
        return np.full(B, theory._start(start))
    return np.array([theory._start(s) for s in start], bool).reshape(B)


def run(t: Tables, x0, prot0, n: int, *, transient: int = 0, keep: int = 0):
    """Iterate every row of ``t`` for ``transient + n`` cycles.

    x0, prot0: (B,) initial states. Returns a dict of the last n cycles: ``log_slope`` (B,)
    sum of log|slope| (-inf if a flat piece is visited), ``onsets`` (B,) L2 onsets,
    ``chatter`` (B,) cycles with chatter; and ``x``, ``prot``, ``s``, ``k`` (B, keep): state
    after each of the last ``keep`` cycles, its color, the slope applied and the onsets.
    """
    x = np.array(x0, float).reshape(-1)
    prot = np.array(prot0, bool).reshape(-1)
    B = x.shape[0]
    keep = min(keep, n)
    hx, hp = np.zeros((B, keep)), np.zeros((B, keep), bool)
    hs, hk = np.zeros((B, keep)), np.zeros((B, keep), np.int64)
    logs, ons, chat = np.zeros(B), np.zeros(B, np.int64), np.zeros(B, np.int64)
    with np.errstate(divide="ignore"):
        for j in range(transient + n):
            x, prot, s, k, h = _step(t, x, prot)
            if j >= transient:
                logs += np.log(np.abs(s))
                ons += k
                chat += h
                r = j - transient - (n - keep)
                if r >= 0:
                    hx[:, r], hp[:, r], hs[:, r], hk[:, r] = x, prot, s, k
    return dict(log_slope=logs, onsets=ons, chatter=chat, x=hx, prot=hp, s=hs, k=hk)


def find_period(xs, prot, *, p_max: int = P_MAX, tol: float = TOL) -> np.ndarray:
    """(B,) smallest p <= p_max such that the last p states repeat p cycles earlier
    (|x_{k+p} - x_k| < tol with equal colors for the last p k) in the histories xs, prot
    (B, L), L >= 2 p_max; 0 where none."""
    B, L = xs.shape
    p_max = min(p_max, L // 2)
    out = np.zeros(B, np.int64)
    for p in range(1, p_max + 1):
        todo = np.flatnonzero(out == 0)
        if todo.size == 0:
            break
        a, b = xs[todo, -1], xs[todo, -1 - p]
        cand = todo[(np.abs(a - b) < tol) & (prot[todo, -1] == prot[todo, -1 - p])]
        if cand.size == 0:
            continue
        seg, prev = xs[cand, L - p :], xs[cand, L - 2 * p : L - p]
        same = np.all(np.abs(seg - prev) < tol, axis=1) & np.all(
            prot[cand, L - p :] == prot[cand, L - 2 * p : L - p], axis=1
        )
        out[cand[same]] = p
    return out


# ---- single orbits (the API of the issue) -------------------------------------------------


def orbit(vbar, alpha3, x0, n: int, start: str = "retraction", **geom):
    """States of L2 at the next n onsets of L1 from ``(x0, start)``: (xs (n,) float,
    protracting (n,) bool, onsets (n,) int): xs[k] after cycle k + 1, onsets[k] the onsets
    of L2 during cycle k + 1 (``Piece.onsets`` of the piece the state fell in)."""
    t = tables(vbar, alpha3, **geom)
    r = run(t, [float(x0)], _start_color(start, 1), n, keep=n)
    return r["x"][0], r["prot"][0], r["k"][0]


def lyapunov(vbar, alpha3, x0: float = 0.0, start: str = "retraction", *, n: int = 20000,
             transient: int = 2000, **geom) -> float:  # fmt: skip
    """Lyapunov exponent (per L1 cycle) of the orbit from (x0, start): the mean of log|slope|
    of the pieces visited over n cycles after ``transient``; -inf if a flat piece is hit."""
    t = tables(vbar, alpha3, **geom)
    r = run(t, [float(x0)], _start_color(start, 1), n, transient=transient)
    return float(r["log_slope"][0] / n)


def rotation_number(vbar, alpha3, x0: float = 0.0, start: str = "retraction", *,
                    n: int = 20000, transient: int = 2000, **geom) -> float:  # fmt: skip
    """L2 protraction onsets per L1 cycle, averaged over n cycles after ``transient``."""
    t = tables(vbar, alpha3, **geom)
    r = run(t, [float(x0)], _start_color(start, 1), n, transient=transient)
    return float(r["onsets"][0] / n)


def periodic_orbit(vbar, alpha3, x0: float = 0.0, start: str = "retraction", *,
                   transient: int = 5000, p_max: int = P_MAX, tol: float = TOL,
                   **geom) -> int:  # fmt: skip
    """Eventual period p <= p_max of the orbit from (x0, start) after ``transient`` cycles
    (the last p states repeat, within ``tol`` and with equal colors), or 0."""
    t = tables(vbar, alpha3, **geom)
    r = run(t, [float(x0)], _start_color(start, 1), 2 * p_max, transient=transient,
            keep=2 * p_max)  # fmt: skip
    return int(find_period(r["x"], r["prot"], p_max=p_max, tol=tol)[0])


# ---- bifurcation diagrams -----------------------------------------------------------------


def bifurcation(vbar_grid, alpha3_grid, *, x0s=None, starts=theory.STARTS, transient: int = 2000,
                n: int = 8000, keep: int = 200, p_max: int = P_MAX, tol: float = TOL,
                **geom):  # fmt: skip
    """Asymptotic states, exponents, rotation numbers and periods of M3's return map.

    The parameter points are ``np.broadcast(vbar_grid, alpha3_grid)`` flattened (a grid of
    one and a scalar of the other is a one-parameter sweep). Initial conditions: every x0 in
    ``x0s`` (default 8 points inside [IPEP, IAEP]) in each color of ``starts``. After
    ``transient`` cycles, n more are run (n >= 2 p_max): exponent and rotation number are
    averages over them, the period is searched in their last 2 p_max states, the last
    ``keep`` states are recorded.

    Returns an xarray Dataset, dims (point, ic, k): x, protracting, onsets (point, ic, k);
    lyapunov, rotation (averages over the n cycles), period (0: none found), q (onsets of L2
    per period: the rotation number is exactly q / period there), chatter (cycles with
    chatter among the n) (point, ic); max_slope (point), the largest |slope| of Sigma_r and
    Sigma_p (a positive exponent needs one above 1); coords
    vbar, alpha3, region (point), x0, start (ic); attrs ``param`` (the swept parameter, or
    "both"), the run lengths and the Fig. 6A curves' names.
    """
    import xarray as xr

    v, a = np.broadcast_arrays(np.asarray(vbar_grid, float), np.asarray(alpha3_grid, float))
    v, a = v.ravel(), a.ravel()
    iaep, ipep = geom.get("iaep", 1.0), geom.get("ipep", -1.0)
    if x0s is None:
        x0s = ipep + (iaep - ipep) * (np.arange(8) + 0.5) / 8
    x0s = np.asarray(x0s, float)
    ic_x = np.tile(x0s, len(starts))
    ic_s = np.repeat(np.asarray(starts), len(x0s))
    if n < 2 * p_max:
        raise ValueError(f"n = {n} must be >= 2 p_max = {2 * p_max}")
    P, n_ic = len(v), len(ic_x)
    t0 = tables(v, a, **geom)
    t = t0.take(np.repeat(np.arange(P), n_ic))
    x0 = np.tile(ic_x, P)
    prot0 = _start_color(list(np.tile(ic_s, P)), P * n_ic)
    L = max(keep, 2 * p_max)
    r = run(t, x0, prot0, n, transient=transient, keep=L)
    per = find_period(r["x"], r["prot"], p_max=p_max, tol=tol)
    k_hist = r["k"]
    q = np.array([k_hist[i, L - p :].sum() if p else 0 for i, p in enumerate(per)])
    shape = (P, n_ic)
    sl = slice(L - keep, L)
    param = "both"
    if np.unique(a).size == 1 and P > 1:
        param = "vbar"
    elif np.unique(v).size == 1 and P > 1:
        param = "alpha3"
    ds = xr.Dataset(
        dict(
            x=(("point", "ic", "k"), r["x"][:, sl].reshape(*shape, keep)),
            protracting=(("point", "ic", "k"), r["prot"][:, sl].reshape(*shape, keep)),
            onsets=(("point", "ic", "k"), r["k"][:, sl].reshape(*shape, keep)),
            lyapunov=(("point", "ic"), (r["log_slope"] / n).reshape(shape)),
            rotation=(("point", "ic"), (r["onsets"] / n).reshape(shape)),
            period=(("point", "ic"), per.reshape(shape)),
            q=(("point", "ic"), q.reshape(shape)),
            chatter=(("point", "ic"), r["chatter"].reshape(shape)),
            max_slope=("point", np.max(np.abs(t0.slope), axis=(1, 2))),
        ),
        coords=dict(
            vbar=("point", v), alpha3=("point", a),
            region=("point", np.array([region(x, y) for x, y in zip(v, a, strict=True)])),
            x0=("ic", ic_x), start=("ic", ic_s),
        ),  # fmt: skip
        attrs=dict(param=param, transient=transient, n=n, keep=keep, p_max=p_max, tol=tol,
                   mechanism=MECH, curves=", ".join(paper.m3_region_boundaries(1.0))),
    )  # fmt: skip
    return ds


def summary(ds) -> dict[str, dict]:
    """Per region: points and orbits; fraction of orbits with a positive exponent (and of
    points with one), the largest exponent, fraction of points whose maps have a slope
    above 1 in magnitude; periods found (period: orbits), fraction without a period
    <= p_max; rotation numbers (the 8 most common: exact "q/p" of periodic orbits, the
    average to 1e-4 otherwise), orbits with chatter."""
    out = {}
    for reg in ("I", "II", "III"):
        sel = ds.region.values == reg
        if not sel.any():
            continue
        lam, per, q = (ds[k].values[sel] for k in ("lyapunov", "period", "q"))
        rot = ds.rotation.values[sel]
        pu, pc = np.unique(per[per > 0], return_counts=True)
        labels = [str(Fraction(int(b), int(a))) if a else f"{r:.4f}"
                  for a, b, r in zip(per.ravel(), q.ravel(), rot.ravel(), strict=True)]  # fmt: skip
        ru, rc = np.unique(labels, return_counts=True)
        top = np.argsort(-rc, kind="stable")[:8]
        out[reg] = dict(
            points=int(sel.sum()), orbits=int(lam.size),
            positive=float(np.mean(lam > 0)), points_positive=float(np.mean((lam > 0).any(1))),
            max_lyapunov=float(np.max(lam)),
            slope_above_1=float(np.mean(ds.max_slope.values[sel] > 1)),
            aperiodic=float(np.mean(per == 0)),
            periods=dict(zip(pu.tolist(), pc.tolist(), strict=True)),
            rotations=dict(zip(ru[top].tolist(), rc[top].tolist(), strict=True)),
            chatter=int(np.sum(ds.chatter.values[sel] > 0)),
        )  # fmt: skip
    return out


def contraction_bound(vbar, alpha3, *, n_max: int = 256, **geom) -> tuple[float, int]:
    """An upper bound on the Lyapunov exponent of *every* orbit (attracting or not): every
    block of n cycles of an orbit applies one piece of Sigma^n (start color = the block's
    first color), so lambda <= max over the pieces of Sigma^n (both starts) of log|slope| / n.
    n doubles from 1 until the bound is negative or n > n_max. Returns (bound, n); with
    ``Fraction`` parameters the pieces (and the sign of the bound) are exact."""
    n, best = 1, (math.inf, 0)
    while n <= n_max:
        s = 0.0
        for start in theory.STARTS:
            m = theory.iterate(MECH, vbar, alpha3, start, n, **geom)
            mx = max(abs(p.slope) for p in m.pieces)
            if mx != mx:  # NaN: too many pieces (theory's max_pieces)
                return best
            s = max(s, mx)
        b = math.log(s) / n if s > 0 else -math.inf
        if b < best[0]:
            best = (b, n)
        if s < 1:
            return best
        n *= 2
    return best


# ---- plots ---------------------------------------------------------------------------------


def crossings(ds) -> list[tuple[float, str]]:
    """Values of the swept parameter where it crosses the Fig. 6A curves
    (``paper.m3_region_boundaries``): [(value, curve name)]."""
    param = ds.attrs["param"]
    out = []
    if param == "alpha3":
        v = float(ds.vbar.values[0])
        lo, hi = float(ds.alpha3.min()), float(ds.alpha3.max())
        for name, val in paper.m3_region_boundaries(v).items():
            if lo <= val <= hi:
                out.append((float(val), name))
    elif param == "vbar":
        a = float(ds.alpha3.values[0])
        g = np.linspace(float(ds.vbar.min()), float(ds.vbar.max()), 20001)
        for name in paper.m3_region_boundaries(1.0):
            f = np.array(paper.m3_region_boundaries(g)[name]) - a
            for i in np.flatnonzero(np.sign(f[:-1]) != np.sign(f[1:])):
                out.append((float(g[i] - f[i] * (g[i + 1] - g[i]) / (f[i + 1] - f[i])), name))
    return sorted(out)


def max_abs_slope(vbar, alpha3, **geom) -> float:
    """Largest |slope| over the pieces of Sigma_r and Sigma_p (an exponent > 0 needs > 1)."""
    return max(float(np.max(np.abs(m.slopes))) for m in maps(vbar, alpha3, **geom))


__all__ = [
    "Tables", "maps", "tables", "region", "run", "find_period", "orbit", "lyapunov",
    "rotation_number", "periodic_orbit", "bifurcation", "summary", "contraction_bound",
    "crossings",
    "max_abs_slope",
]  # fmt: skip
