"""Combined one-way mechanisms on a pair: fixed sets, multipliers and convergence over couplings
and speed (issue 17 item 3; the discussion's M1 + M2 "funnel" question, ``docs/beyond.md``).

L1 drives L2 through several mechanisms at once (``theory.geometry`` already takes a tuple).
For one parameter point ``cell`` lists the fixed sets of the first return map Sigma over both
colours (``theory.fixed_points``: isolated points with their one-sided multipliers, neutral
continua with classified edges) and summarises them; ``basin`` iterates the exact first return
maps from a grid of start positions to measure where they end and how fast they get there.
``chart`` maps both over a grid of two swept parameters: two couplings at a fixed speed (dims
``alpha1``, ``alpha2``, ... with ``vbar`` a scalar coordinate) or the speed and one coupling
(dims ``vbar``, ``alpha<i>``), the other couplings fixed (scalar coordinates).

Arithmetic (what the numbers can be trusted for):

- the fixed sets are computed in exact rationals: every input float is read as the decimal it
  prints as (``0.9 -> 9/10``, as ``theory.geometry`` reads geometry floats), so the pieces,
  slopes, fixed points and their phases are exact rationals, rounded to float only when stored
  (classification tolerances 1e-9 on exact values). Continua keep ``theory.fixed_points``'
  classes; isolated points are reclassified by ``local_class``, which keeps the orientation
  of a negative multiplier, and a point found on a breakpoint from both pieces is kept once;
- the basins and cycle counts iterate those exact pieces in float64 from ``nx`` equally spaced
  start positions per colour (fractions are sample counts, good to 1/nx; a start within float
  rounding of a breakpoint may take the neighbouring piece, a set of measure zero).
"""

from __future__ import annotations

import math
from fractions import Fraction
from typing import NamedTuple

import numpy as np

from legjax.theory import returnmap
from legjax.theory.returnmap import FixedSet, PiecewiseMap, domain_sides, local_class

MECHANISMS = (1, 2, 3)
EPS_STATE = 1e-3  # "within 1e-3": the convergence target of the cycle counts (state and phase)
# a start "converges" to a stable point if it ends within this of it: after n_max = 400 cycles
# every start of a point contracting by <= 0.95 a cycle is within 2 * 0.95^400 = 2.5e-9
END_TOL = 1e-6
FIELDS = {
    "n_stable": "isolated stable fixed points of Sigma (both colours; ``local_class``)",
    "n_half_stable": "half-stable isolated fixed points and half-stable continuum edges",
    "n_unstable": "unstable isolated fixed points",
    "n_neutral": "neutral continua of fixed points",
    "neutral_r": "measure (fraction of D) of the neutral continua of retracting states",
    "neutral_p": "measure (fraction of D) of the neutral continua of protracting states",
    "funnel_r": "phase width (cycles) of the onsets on retracting neutral continua",
    "funnel_p": "phase width (cycles) of the onsets on protracting neutral continua",
    "rate": "slowest contraction per cycle over the stable fixed points (NaN: none)",
    "mult_left": "that fixed point's multiplier on its left (slope of Sigma; NaN: a jump)",
    "mult_right": "that fixed point's multiplier on its right (slope of Sigma; NaN: a jump)",
    "phase": "relative phase phi* (cycles) of that fixed point's onset of L2 (NaN: not 1:1)",
    "steps": "onsets of L2 per L1 cycle at that fixed point (0: none or chatter)",
    "basin_stable": "fraction of starts (both colours) that converge to a stable fixed point",
    "basin_stable_r": "the same over the retracting starts only (Figs. 4C, 5C, 6C: Sigma_r)",
    "basin_neutral": "fraction of starts that end on a neutral continuum",
    "basin_periodic": "fraction of starts that end on a periodic orbit of period 2..8",
    "period": "commonest period of those orbits (L1 cycles; 0: none)",
    "cycles_state": "max over the stable basin of cycles until |x - x*| <= 1e-3 for good",
    "cycles_phase": "max over the stable basin of cycles until |phi - phi*| <= 1e-3 for good",
}


class Cell(NamedTuple):
    """The fixed-set summary of Sigma at one point (``FIELDS`` documents each number); ``sets``:
    the ``FixedSet`` list it summarises, positions in config units."""

    n_stable: int
    n_half_stable: int
    n_unstable: int
    n_neutral: int
    neutral_r: float
    neutral_p: float
    funnel_r: float
    funnel_p: float
    rate: float
    mult_left: float
    mult_right: float
    phase: float
    steps: int
    sets: tuple[FixedSet, ...]


class Basin(NamedTuple):
    """Where the starts of both colours end after ``n_max`` cycles and how fast (``FIELDS``).
    Cycle counts are -1 where no start converges to a stable fixed point."""

    basin_stable: float
    basin_stable_r: float
    basin_neutral: float
    basin_periodic: float
    period: int
    cycles_state: int
    cycles_phase: int


def exact(v) -> Fraction:
    """A number as an exact rational: floats as the decimals they print as (``repr``)."""
    return Fraction(repr(float(v))) if isinstance(v, float | np.floating) else Fraction(v)


def _args(couplings: dict[int, float]) -> tuple[tuple[int, ...], tuple[Fraction, ...]]:
    """(mechanism tuple, exact alphas) in mechanism order, for ``theory.geometry``."""
    if not couplings or any(m not in MECHANISMS for m in couplings):
        raise ValueError(f"couplings must map mechanisms 1, 2, 3 to alphas, got {couplings!r}")
    mechs = tuple(sorted(couplings))
    return mechs, tuple(exact(couplings[m]) for m in mechs)


def cell(couplings: dict[int, float], vbar, **geom) -> Cell:
    """Fixed sets of Sigma for L1 -> L2 through ``couplings`` ({mechanism: alpha}) at speed
    ``vbar``, in exact rationals (module docstring). Geometry keywords: iaep, ipep, c, vp."""
    mechs, alphas = _args(couplings)
    v = exact(vbar)
    sets = tuple(returnmap.fixed_points(mechs, v, alphas, **geom))
    maps = {c: returnmap.first_return(mechs, v, alphas, s, **geom)
            for c, s in ((False, "retraction"), (True, "protraction"))}  # fmt: skip
    g = maps[False].geometry
    D, T1 = float(g.D), float(g.T1)
    iso = [s for s in sets if s.lo == s.hi]
    cont = [s for s in sets if s.lo < s.hi]
    local = {id(s): local_class(*domain_sides(s, g)) for s in iso}
    stable = [s for s in iso if local[id(s)][0] == "stable"]
    half = sum(local[id(s)][0] == "half-stable" for s in iso)
    half += sum(e[1] == "half-stable" for s in cont for e in s.edges)
    rate = mult_l = mult_r = phase = math.nan
    steps = 0
    if stable:
        slow = max(stable, key=lambda s: local[id(s)][1])
        rate = local[id(slow)][1]
        mult_l, mult_r = (math.nan if m is None else float(m) for m in domain_sides(slow, g))
        phase, steps = _onset_at(maps[slow.protracting], slow.lo, T1)
    width = {c: sum(s.hi - s.lo for s in cont if s.protracting == c) / D for c in (False, True)}
    funnel = {c: _union([iv for s in cont if s.protracting == c
                         for iv in _phases(maps[c], s.lo, s.hi, T1)])
              for c in (False, True)}  # fmt: skip
    return Cell(
        n_stable=len(stable), n_half_stable=int(half),
        n_unstable=sum(local[id(s)][0] == "unstable" for s in iso), n_neutral=len(cont),
        neutral_r=width[False], neutral_p=width[True], funnel_r=funnel[False],
        funnel_p=funnel[True], rate=rate, mult_left=mult_l, mult_right=mult_r, phase=phase,
        steps=steps, sets=sets,
    )  # fmt: skip


def _onset_at(m: PiecewiseMap, x: float, T1: float) -> tuple[float, int]:
    """(phi of the first onset of L2, onsets of L2) in the cycle started at x; phi is NaN
    where the cycle has no onset, several, or chatter (then onsets counts as 0)."""
    p = m.pieces[int(m.index(np.array([x]))[0])]
    chatter = p.chatter or any("chatter" in c for c in p.sequence)
    if chatter:
        return math.nan, 0
    if p.onsets != 1:
        return math.nan, p.onsets
    return float(np.mod(float(p.onset_time.at(Fraction(x))) / T1, 1.0)), 1


def _phase_at(m: PiecewiseMap, x: float, T1: float) -> float:
    return _onset_at(m, x, T1)[0]


def _phases(m: PiecewiseMap, lo: float, hi: float, T1: float) -> list[tuple[float, float]]:
    """Phase intervals of the onsets of the pieces of ``m`` over [lo, hi] (ends clipped to
    [0, 1], not wrapped, as ``Asymptotic.density`` does)."""
    out = []
    for p in m.pieces:
        a, b = max(float(p.lo), lo), min(float(p.hi), hi)
        if b <= a or p.onsets != 1 or p.chatter:
            continue
        f = np.clip([float(p.onset_time.at(Fraction(x))) / T1 for x in (a, b)], 0.0, 1.0)
        out.append((float(min(f)), float(max(f))))
    return out


def neutral_phases(couplings: dict[int, float], vbar, c: Cell | None = None,
                   **geom) -> list[tuple[float, float]]:  # fmt: skip
    """The phase intervals (cycles) of L2's onsets on every neutral continuum (both colours),
    and each stable point's phase as a zero-width interval: the phases a run can settle to
    (besides periodic orbits)."""
    mechs, alphas = _args(couplings)
    c = cell(couplings, vbar, **geom) if c is None else c
    v = exact(vbar)
    maps = {col: returnmap.first_return(mechs, v, alphas, s, **geom)
            for col, s in ((False, "retraction"), (True, "protraction"))}  # fmt: skip
    T1 = float(maps[False].geometry.T1)
    out = [iv for s in c.sets if s.lo < s.hi for iv in _phases(maps[s.protracting], s.lo,
                                                                 s.hi, T1)]  # fmt: skip
    g = maps[False].geometry
    for s in c.sets:
        if s.lo == s.hi and local_class(*domain_sides(s, g))[0] == "stable":
            phi = _phase_at(maps[s.protracting], s.lo, T1)
            out.append((phi, phi))
    return sorted(out)


def _union(intervals: list[tuple[float, float]]) -> float:
    """Total length of a union of intervals."""
    total, end = 0.0, -math.inf
    for a, b in sorted(intervals):
        if b > end:
            total += b - max(a, end)
            end = b
    return total


class _Table(NamedTuple):
    """A first return map as float arrays for vectorised iteration (pieces in x order)."""

    edges: np.ndarray  # (n + 1,)
    slope: np.ndarray  # (n,)
    intercept: np.ndarray
    prot: np.ndarray  # (n,) bool, colour of the image
    ta: np.ndarray  # first onset time a + b x (NaN where the phase is undefined)
    tb: np.ndarray


def _table(m: PiecewiseMap) -> _Table:
    ok = np.array([p.onsets == 1 and not p.chatter for p in m.pieces])
    ta = np.array([float(p.onset_time.a) if p.onset_time is not None else 0.0 for p in m.pieces])
    tb = np.array([float(p.onset_time.b) if p.onset_time is not None else 0.0 for p in m.pieces])
    return _Table(m.breakpoints, m.slopes, m.intercepts, m.colors,
                  np.where(ok, ta, np.nan), np.where(ok, tb, np.nan))  # fmt: skip


def _step(tabs, x, prot):
    """One cycle of every start: (x, prot, onset time) with Sigma_r / Sigma_p by colour."""
    x1, p1, t = np.empty_like(x), np.empty_like(prot), np.empty_like(x)
    for colour, tb in tabs.items():
        sel = prot == colour
        i = np.clip(np.searchsorted(tb.edges, x[sel], side="right") - 1, 0, len(tb.slope) - 1)
        xs = x[sel]
        x1[sel] = tb.slope[i] * xs + tb.intercept[i]
        p1[sel] = tb.prot[i]
        t[sel] = tb.ta[i] + tb.tb[i] * xs
    return x1, p1, t


def basin(couplings: dict[int, float], vbar, c: Cell | None = None, *, nx: int = 201,
          n_max: int = 400, **geom) -> Basin:  # fmt: skip
    """Iterate the exact Sigma_r / Sigma_p in float64 from ``nx`` equally spaced positions of
    each colour (ends included) for ``n_max`` cycles; a start ends on a stable fixed point
    (within END_TOL, same colour), on a neutral continuum (fixed to 1e-12 inside one), on a
    periodic orbit (period 2..8) or elsewhere (unconverged, chaotic). ``c``: the point's
    ``cell`` (computed if None)."""
    mechs, alphas = _args(couplings)
    v = exact(vbar)
    c = cell(couplings, vbar, **geom) if c is None else c
    maps = {col: returnmap.first_return(mechs, v, alphas, s, **geom)
            for col, s in ((False, "retraction"), (True, "protraction"))}  # fmt: skip
    tabs = {col: _table(m) for col, m in maps.items()}
    T1 = float(maps[False].geometry.T1)
    lo, hi = float(maps[False].pieces[0].lo), float(maps[False].pieces[-1].hi)
    x = np.tile(np.linspace(lo, hi, nx), 2)
    prot = np.repeat([False, True], nx)
    xs, ps, phis = [x], [prot], []
    for _ in range(n_max):
        x, prot, t = _step(tabs, x, prot)
        xs.append(x)
        ps.append(prot)
        phis.append(np.mod(t / T1, 1.0))
    X, P, PHI = np.array(xs), np.array(ps), np.array(phis)  # (n_max + 1, 2 nx), (n_max, 2 nx)
    at_stable = np.zeros(x.shape, bool)
    cyc_x, cyc_phi = np.full(x.shape, -1), np.full(x.shape, -1)
    g = maps[False].geometry
    for s in c.sets:
        if not (s.lo == s.hi and local_class(*domain_sides(s, g))[0] == "stable"):
            continue
        end = (np.abs(X[-1] - s.lo) <= END_TOL) & (P[-1] == s.protracting)
        near = (np.abs(X - s.lo) <= EPS_STATE) & (P == s.protracting)
        phi_s = _phase_at(maps[s.protracting], s.lo, T1)
        dphi = np.abs(np.mod(PHI - phi_s + 0.5, 1.0) - 0.5)
        cyc_x = np.where(end, _settle(near), cyc_x)
        # no 1:1 phase at the point (several onsets a cycle): no phase count
        cyc_phi = np.where(end, _settle(dphi <= EPS_STATE) if phi_s == phi_s else -1, cyc_phi)
        at_stable |= end
    on_neutral = np.zeros(x.shape, bool)
    still = np.abs(X[-1] - X[-2]) <= 1e-12
    for s in c.sets:
        if s.lo < s.hi:
            on_neutral |= still & (P[-1] == s.protracting) & (X[-1] >= s.lo - 1e-12) & (
                X[-1] <= s.hi + 1e-12)  # fmt: skip
    on_neutral &= ~at_stable
    periodic, period = _periodic(X, P, ~(at_stable | on_neutral))
    n = len(x)
    return Basin(
        basin_stable=float(at_stable.sum() / n), basin_stable_r=float(at_stable[:nx].mean()),
        basin_neutral=float(on_neutral.sum() / n),
        basin_periodic=float(periodic.sum() / n), period=period,
        cycles_state=int(cyc_x[at_stable].max()) if at_stable.any() else -1,
        cycles_phase=int(cyc_phi[at_stable].max()) if at_stable.any() else -1,
    )  # fmt: skip


def _periodic(X, P, rest, max_period: int = 8):
    """Starts in ``rest`` whose last states repeat with a period 2..max_period (to 1e-9, same
    colours, over the last 2 periods), and the commonest such smallest period (0: none)."""
    per = np.zeros(X.shape[1], int)
    for p in range(2, max_period + 1):
        if len(X) <= 2 * p:
            break
        same = np.ones(X.shape[1], bool)
        for k in range(1, p + 1):
            same &= (np.abs(X[-k] - X[-k - p]) <= 1e-9) & (P[-k] == P[-k - p])
        per = np.where((per == 0) & same & rest, p, per)
    hit = per > 0
    return hit, int(np.bincount(per[hit]).argmax()) if hit.any() else 0


def _settle(ok: np.ndarray) -> np.ndarray:
    """(cycles, starts) bool -> per start the first cycle from which ``ok`` holds to the end
    (len if it never does)."""
    bad = ~ok[::-1]
    last_bad = np.where(bad.any(axis=0), len(ok) - np.argmax(bad, axis=0), 0)
    return last_bad


def chart(axes: dict[str, np.ndarray], fixed: dict[str, float], *, nx: int = 201,
          n_max: int = 400, progress=None, **geom):  # fmt: skip
    """The ``Cell`` and ``Basin`` fields over a grid of two swept parameters, as an
    ``xarray.Dataset``.

    axes: two of ``vbar``, ``alpha1``, ``alpha2``, ``alpha3`` -> 1-D grids (the dims, in this
        order). fixed: the remaining ones that act -> values (scalar coordinates; a coupling
        neither swept nor fixed is absent, i.e. 0); ``vbar`` must be in one of them.
    Returns dims ``axes`` with every ``FIELDS`` variable. ``progress(done, total)`` per cell.
    """
    import xarray as xr

    names = (*axes, *fixed)
    if len(axes) != 2 or "vbar" not in names or len(set(names)) != len(names) or any(
            k != "vbar" and not (k.startswith("alpha") and k[5:] in "123" and k[5:])
            for k in names):  # fmt: skip
        raise ValueError(f"chart: two axes among vbar, alpha1..alpha3 and the rest fixed, got "
                         f"axes {list(axes)}, fixed {list(fixed)}")  # fmt: skip
    (d0, g0), (d1, g1) = ((k, np.asarray(v, float)) for k, v in axes.items())
    out = {k: np.full((len(g0), len(g1)), np.nan) for k in FIELDS}
    for i, a in enumerate(g0):
        for j, b in enumerate(g1):
            p = {**fixed, d0: float(a), d1: float(b)}
            vbar = p.pop("vbar")
            coup = {int(k[5:]): val for k, val in p.items()}
            c = cell(coup, vbar, **geom)
            bs = basin(coup, vbar, c, nx=nx, n_max=n_max, **geom)
            for k in FIELDS:
                out[k][i, j] = getattr(c, k) if k in Cell._fields else getattr(bs, k)
            if progress is not None:
                progress(i * len(g1) + j + 1, len(g0) * len(g1))
    ints = {"n_stable", "n_half_stable", "n_unstable", "n_neutral", "steps", "period",
            "cycles_state", "cycles_phase"}  # fmt: skip
    data = {k: ((d0, d1), out[k].astype(np.int32) if k in ints else out[k], {"long_name": doc})
            for k, doc in FIELDS.items()}  # fmt: skip
    ds = xr.Dataset(data, coords={d0: (d0, g0), d1: (d1, g1),
                                  **{k: ((), float(v)) for k, v in fixed.items()}})  # fmt: skip
    mech = sorted(int(k[5:]) for k in names if k != "vbar")
    ds.attrs.update({"kind": "combined_chart", "title": "fixed sets of Sigma, L1 -> L2 by "
                     + " + ".join(f"M{m}" for m in mech), "nx": nx, "n_max": n_max,
                     "arithmetic": "fixed sets in exact rationals (inputs read as decimals); "
                     "basins by float64 iteration of the exact pieces",
                     **{k: float(v) for k, v in geom.items()}})  # fmt: skip
    return ds
