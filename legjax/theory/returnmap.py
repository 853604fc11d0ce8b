"""Return maps, their iterates and asymptotic forms, phase maps and densities (sects. 3-5).

Every object here is computed exactly from the event-driven dynamics (``legjax.theory.cycle``), for
any mechanism or combination of mechanisms and any (vbar, alpha): the pieces of a map are
the intervals of initial positions that undergo the same sequence of intersections, found as
roots of linear equations. Nothing is read off a grid. With ``fractions.Fraction`` arguments
every number is an exact rational.

Conventions (``docs/theory.md``): positions in [IPEP, IAEP]; a map is right-continuous (a
breakpoint belongs to the piece on its right; the value *at* a breakpoint is a measure-zero
choice); "protracting" is the color of the image (True = v_p, gray in the paper).

Public API (names promised in the issues)::

    m = first_return(mechanism, vbar, alpha, start)    # start: "retraction" | "protraction"
    x1, protracting = m(x); m.breakpoints
    iterate(mechanism, vbar, alpha, start, n)           # Sigma^n
    iterations(mechanism, vbar, alpha, start)(x)        # smallest l, Sigma^(l+1) = Sigma^l
    phi_star(mechanism, vbar, alpha, start)(x)          # phi* in [0, 1), NaN where undefined
    asymptotic(...), density(...), fixed_points(...)
"""

from __future__ import annotations

import bisect
import dataclasses
import functools
import math
import warnings
from collections.abc import Callable
from fractions import Fraction

import numpy as np

from legjax.theory import jump
from legjax.theory.cycle import (
    _SAFETY,
    EXACT_BUDGET,
    Aff,
    Fl,
    Geometry,
    Num,
    Oracle,
    TooCostly,
    Undecided,
    _amap,
    _asub,
    _at,
    _fl,
    _q4,
    _root,
    _sign_at,
    fmax,
    one_cycle,
)

# skip the cycles of a guarded probe that provably repeat one path (``jump``); False: run
# every cycle (the reference path of benchmarks/bench_chart.py and the tests)
JUMP = True
STARTS = ("retraction", "protraction")
MICRO = 1e-12  # float pieces narrower than this are rounding artefacts (see _walk)
TOL = 1e-12  # float tolerance of "equal" states and of convergence in the limit
STATUS = ("finite", "limit", "periodic", "none")
# how plain float inputs are computed: "guarded" (default) decides every branch as exact
# arithmetic on the same floats does (guarded floats, ``Fraction`` fallback); "float" is the
# plain float walk, tolerance-based and fast, whose branches can differ from the exact ones
ARITHMETIC = ("guarded", "float")
_GEOM = dict(iaep=1.0, ipep=-1.0, c=0.1, vp=1.0)  # geometry()'s defaults


def geometry(mechanism, vbar, alpha, *, iaep=1.0, ipep=-1.0, c=0.1, vp=1.0) -> Geometry:
    """The pair geometry for ``mechanism`` (1, 2, 3 or a tuple such as (1, 2)) with strengths
    ``alpha`` (a number, or a tuple matching ``mechanism``)."""
    mechs = tuple(mechanism) if isinstance(mechanism, tuple | list) else (mechanism,)
    alphas = tuple(alpha) if isinstance(alpha, tuple | list) else (alpha,)
    if len(mechs) != len(alphas):
        raise ValueError(f"mechanism {mechanism!r} needs {len(mechs)} alpha values, got {alpha!r}")
    if any(m not in (1, 2, 3) for m in mechs) or len(set(mechs)) != len(mechs):
        raise ValueError(
            f"mechanism must be 1, 2, 3 or a tuple of distinct ones, got {mechanism!r}"
        )
    nums = dict(vbar=vbar, iaep=iaep, ipep=ipep, c=c, vp=vp)
    _check(nums, mechs, alphas)
    if any(isinstance(v, Fraction) for v in (vbar, *alphas)):
        # exact mode: every number rational, floats read as the decimals they print as
        nums = {k: _rational(v) for k, v in nums.items()}
        alphas = tuple(_rational(v) for v in alphas)
    elif any(type(v) is Fl for v in (vbar, *alphas)):
        # guarded floats: every branch decided as in exact arithmetic or Undecided
        nums = {k: v if type(v) is Fl else Fl(float(v)) for k, v in nums.items()}
        alphas = tuple(v if type(v) is Fl else Fl(float(v)) for v in alphas)
    else:
        nums = {k: float(v) for k, v in nums.items()}
        alphas = tuple(float(v) for v in alphas)
    zero = alphas[0] * 0
    a = [zero, zero, zero]
    for m, al in zip(mechs, alphas, strict=True):
        a[m - 1] = al
    return Geometry(nums["vbar"], tuple(a), nums["iaep"], nums["ipep"], nums["c"], nums["vp"])


def _check(nums: dict, mechs: tuple, alphas: tuple) -> None:
    """Refuse a geometry where the model is undefined: every number finite, vbar > 0,
    iaep > ipep, vp > 0, c in [0, 1] (``legjax.config`` checks the same, and refuses c = 0
    and c = 1 as well)."""
    val = {k: float(v.v if type(v) is Fl else v) for k, v in nums.items()}
    for m, a in zip(mechs, alphas, strict=True):
        if not math.isfinite(float(a.v if type(a) is Fl else a)):
            raise ValueError(f"alpha of mechanism {m} must be finite, got {a!r}")
    for k, v in val.items():
        if not math.isfinite(v):
            raise ValueError(f"{k} must be finite, got {nums[k]!r}")
    if not val["vbar"] > 0:
        raise ValueError(f"vbar must be > 0, got {nums['vbar']!r}")
    if not val["iaep"] > val["ipep"]:
        raise ValueError(f"iaep ({nums['iaep']!r}) must be greater than ipep ({nums['ipep']!r})")
    if not val["vp"] > 0:
        raise ValueError(f"vp must be > 0 (protraction velocity), got {nums['vp']!r}")
    if not 0 <= val["c"] <= 1:
        raise ValueError(f"c must lie in [0, 1] (M2 window, eq. 3), got {nums['c']!r}")


def _rational(v) -> Fraction:
    return Fraction(str(v)) if isinstance(v, float) else Fraction(v)


def _start(start: str) -> bool:
    if start not in STARTS:
        raise ValueError(f"start must be one of {STARTS}, got {start!r}")
    return start == "protraction"


@dataclasses.dataclass(frozen=True)
class Piece:
    """One linear piece of an iterated map on the open interval (lo, hi) of start positions.

    slope, intercept: the image position ``slope * x + intercept`` after ``cycles`` cycles.
    protracting: color of the image. sequence: the pieces of IAEP ("s0") and PEP_2 hit in
    each cycle. onsets: onsets of L2 in the last cycle; onset_time: the first of them, in local
    time of that cycle, affine in x (None when there is none). chatter: any onset with the PEP
    above the AEP. status / l: "finite" (Sigma^(l+1) = Sigma^l exactly, phi* reached after l
    cycles), "limit" (converged to TOL after l cycles without ever being reached: M3),
    "periodic" (l = period p; q = onsets of L2 in p cycles), "none" (not within the cap).
    """

    lo: Num
    hi: Num
    slope: Num
    intercept: Num
    protracting: bool
    sequence: tuple[tuple[str, ...], ...]
    onsets: int
    onset_time: Aff | None
    chatter: bool
    status: str
    l: int  # noqa: E741  (the paper's name)
    q: int
    cycles: int
    phase_l: int = -1
    # guarded floats: the recorded form whose exact root is ``lo`` (None: lo is exact)
    lo_form: tuple | None = dataclasses.field(default=None, compare=False, repr=False)
    # guarded floats: () -> the exact (slope, intercept, onset_time) of the piece
    exact: Callable | None = dataclasses.field(default=None, compare=False, repr=False)

    @property
    def phase_defined(self) -> bool:
        """phi* exists: converged (finite or limit), one onset in the repeated cycle, no
        chatter."""
        return self.status in ("finite", "limit") and self.onsets == 1 and not self.chatter


def _delta(s1, s0, lo, hi) -> float | Fl:
    """max over [lo, hi] of |state1(x) - state0(x)|; inf if the colors differ. Guarded
    floats: an enclosure of it (``fmax`` decides nothing)."""
    if s1[1] != s0[1]:
        return math.inf
    f, g = s1[0], s0[0]
    if type(lo) is Fl and type(f[0]) is Fl and type(g[0]) is Fl:
        # fmax(abs(d.at(lo)), abs(d.at(hi))) on the fused kernels (the same operations)
        d = _asub(f, g)
        u, w = _at(d, lo), _at(d, hi)
        uv, ue, wv, we = abs(u.v), u.e, abs(w.v), w.e
        if uv - ue >= wv + we:
            return Fl(uv, ue)
        if wv - we >= uv + ue:
            return Fl(wv, we)
        return Fl(max(uv, wv), max(ue, we))
    d = f - g
    if type(lo) is Fl:
        return fmax(abs(d.at(lo)), abs(d.at(hi)))
    return float(max(abs(d.at(lo)), abs(d.at(hi))))


def _exact_semantics(g: Geometry) -> bool:
    """Fraction (exact) or Fl (guarded: decides as exact or raises ``Undecided``)."""
    return isinstance(g.vbar, Fraction) or type(g.vbar) is Fl


class _Shadow:
    """Exact one-cycle maps of a guarded walk, for its zero tests.

    Whether Sigma^(l+1) = Sigma^l on a piece is a zero test that rounding errors can never
    decide. Given the decisions taken in a cycle (all exact, or ``Undecided``), the cycle is
    an affine map y -> s y + t of L2's state, its coefficients rational functions of the
    geometry alone: replaying those decisions once in rationals (``_Replay``) gives them
    exactly, and composing them gives the exact state after every cycle as an affine form in
    x0. Maps are cached by decision path, so a walk pays for each path once.
    """

    def __init__(self, g: Geometry, max_events: int):
        self.spent = [0]  # exact work of the walk's oracles (cycle.EXACT_BUDGET)
        self.g = g.exact()
        self.segs, self.max_events, self.maps, self.forms = self.g.segments(), max_events, {}, {}
        self.rounded: dict = {}  # the maps' coefficients as guarded floats
        # (colour, prefix) -> the two sides (f, g) of the comparison after the prefix, kept
        # by the full replays of ``cycle``: ``form`` subtracts them when asked (most forms
        # asked for are those of a cycle already replayed), instead of a replay of its own
        self.sides: dict = {}
        self.path_forms: dict = {}  # theory.jump.path_forms's cache

    def cycle(self, prot: bool, signs: tuple[int, ...]):
        """(state map, color, onset-time map or None) of one cycle, affine in the start y."""
        key = (prot, signs)
        if key not in self.maps:
            y = Aff(Fraction(0), Fraction(1))
            orc = _Replay(signs, sides=[])
            out = one_cycle(self.g, self.segs, y, prot, orc, self.max_events, corners=False)
            t = out.onsets[0].t if out.onsets else None  # the first onset's time
            self.maps[key] = (out.x, out.prot, t)
            for i, fg in enumerate(orc.sides):  # a form depends on its prefix alone
                self.sides.setdefault((prot, signs[:i]), fg)
        return self.maps[key]

    def cycle_forms(self, prot: bool, signs: tuple[int, ...]) -> list[Aff]:
        """The forms (f - g, affine in the start y) of every comparison of the cycle on the
        decision path (prot, signs), in order."""
        self.cycle(prot, signs)
        return [self._form((prot, signs[:i])) for i in range(len(signs))]

    def _form(self, key) -> Aff:
        """The form cached for key = (colour, prefix), from a replay's sides; KeyError if no
        replay has met it."""
        if key not in self.forms:
            f, g = self.sides[key]
            if type(f) is not Aff:  # the integers of the rational cycle
                f, g = _q4(*f), _q4(*g)
            self.forms[key] = f - g
        return self.forms[key]

    def form(self, state: Aff, prot: bool, prefix: tuple[int, ...], x=None) -> Aff:
        """The exact form (affine in x0) of the comparison that follows the decisions
        ``prefix`` in a cycle started from the exact state ``state`` with color ``prot``.

        x: the exact probe point. Given with a long prefix (a chattering cycle, whose
        comparisons often all tie), the replay goes on to the end of the cycle, deciding the
        comparisons after ``prefix`` exactly at x, and caches their forms too: the next
        undecided comparison of the same cycle then costs nothing instead of a replay from
        the cycle's start (each replay costs its prefix, a cycle of n ties O(n^2)). A form
        depends on its prefix alone, so a continuation that decides otherwise than the
        guarded cycle later does only caches forms nobody asks for."""
        key = (prot, prefix)
        if key not in self.forms and key in self.sides:
            self._form(key)
        if key not in self.forms:
            y = Aff(Fraction(0), Fraction(1))
            go_on = (state, x) if x is not None and len(prefix) >= _CONTINUE else None
            orc = _Replay(prefix, stop=True, forms=(self.forms, prot, go_on))
            try:
                one_cycle(self.g, self.segs, y, prot, orc, self.max_events, corners=False)
            except _Found as f:
                self.forms[key] = f.h
            if key not in self.forms:
                raise AssertionError("the replayed cycle made fewer comparisons than recorded")
        return _compose(self.forms[key], state)


@functools.lru_cache(maxsize=8)
def _shadow(g: Geometry, max_events: int) -> _Shadow:
    """One ``_Shadow`` per guarded geometry, shared by its walks (both starts, Sigma, Sigma*)."""
    return _Shadow(g, max_events)


class _Found(Exception):  # noqa: N818  (not an error: the form a replay stops at)
    def __init__(self, h: Aff):
        self.h = h


# a prefix at least this long (a chattering cycle) is replayed on to the cycle's end
_CONTINUE = 8
_SHORT = 24  # _Replay: replays of at most this many signs run on integers (cycle._one_cycle_q)


class _Replay:
    """An oracle that returns recorded signs (``Oracle.trace``) in order; ``stop``: at the
    first comparison past them, raise ``_Found`` with its form (f - g, affine in y).

    forms: (cache, color, go_on) of ``_Shadow.form``; with go_on = (exact state, exact probe
    point) the comparisons past the signs are decided exactly there (as ``Oracle`` decides
    them exactly: the sign at x, ties by the slope) and their forms cached by prefix."""

    def __init__(self, signs, stop: bool = False, forms=None, sides=None):
        self.signs, self.stop, self.forms = tuple(signs), stop, forms
        self.done: list[int] = []
        self.sides = sides  # a list: every comparison's (f, g) is appended to it
        # a short cycle is replayed on unreduced integers (``cycle._one_cycle_q``); a long
        # one (chatter: ~130 comparisons, up to 64 events) grows them faster than reducing
        # them pays back, so it stays in ``Fraction``
        self.short = len(self.signs) <= _SHORT and not (forms and forms[2])
        self._yx = None  # go_on: the exact state at the probe point

    def next4(self, f: tuple, g: tuple) -> int:
        """``_next`` of two forms given as integers (an, ad, bn, bd) = an / ad + bn / bd y,
        by the rational cycle (``cycle._one_cycle_q``); ``Fraction`` forms are built only
        past the recorded signs."""
        return self._next(f, g, integers=True)

    def _next(self, f, g, integers: bool = False) -> int:
        i = len(self.done)
        if self.sides is not None:
            self.sides.append((f, g))
        if i < len(self.signs):
            sg = self.signs[i]
            self.done.append(sg)
            return sg
        return self._past(_q4(*f), _q4(*g)) if integers else self._past(f, g)

    def _past(self, f: Aff, g: Aff) -> int:
        """The comparison after the recorded signs (module docstring)."""
        if self.forms is not None and self.forms[2] is not None:
            cache, prot, (state, x) = self.forms
            h = f - g
            cache.setdefault((prot, tuple(self.done)), h)
            # the sign of he = h(state) at x, he = _compose(h, state), as Oracle decides it;
            # he.a + he.b x = h.a + h.b y(x), y(x) the state at x, computed once per replay
            if self._yx is None:
                self._yx = state.a + state.b * x
            sv = _sign_at(h, self._yx)
            sg = sv if sv else (h.b * state.b > 0) - (h.b * state.b < 0)
        elif self.stop:
            raise _Found(f - g)
        else:
            raise AssertionError("the replayed cycle made more comparisons than recorded")
        self.done.append(sg)
        return sg

    def lt(self, f, g) -> bool:
        return self._next(f, g) < 0

    def le(self, f, g) -> bool:
        return self._next(f, g) <= 0


def _compose(m: Aff, s: Aff) -> Aff:
    """m(s(x0)) for m affine in the state and s the state, affine in x0."""
    return Aff(m.a + m.b * s.a, m.b * s.b)


_POWER_RUN = 4  # _Chain.state: runs of this many cycles on one path are one power


class _Chain:
    """The exact states of one guarded probe, affine in x0, composed on demand from the
    exact one-cycle maps (``_Shadow``) of the decision paths its cycles took."""

    def __init__(self, shadow: _Shadow):
        self.shadow, self.keys = shadow, []
        self.ex = {0: Aff(Fraction(0), Fraction(1))}  # k -> exact state, where computed
        self.known = [0]  # the k of ``ex``, sorted

    def state(self, k: int) -> Aff:
        """The exact state after k cycles, from the nearest one computed before it: a run
        of L >= ``_POWER_RUN`` cycles on one path (skipped cycles, a slow drift) as the
        L-th power of its map in one step (rationals: the same value as L compositions, at
        the cost of one, where the compositions' denominators grow with every cycle)."""
        if k in self.ex:
            return self.ex[k]
        j = self.known[bisect.bisect_right(self.known, k) - 1]
        st, keys = self.ex[j], self.keys
        while j < k:
            key, n = keys[j], 1
            while j + n < k and keys[j + n] == key:
                n += 1
            m = self.shadow.cycle(*key)[0]
            if n < _POWER_RUN:
                n = 1
            elif m.b == 1:
                m = Aff(m.a * n, m.b)
            else:
                sn = m.b**n
                m = Aff(m.a * (sn - 1) / (m.b - 1), sn)
            st, j = _compose(m, st), j + n
            self.ex[j] = st
            bisect.insort(self.known, j)
        return st

    def step(self, k: int, x: Aff) -> Aff:
        """Cycle k applied to the guarded state x as one affine map y -> t + s y, its
        coefficients the exact ones rounded: the bounds then grow by |s| a cycle."""
        key = self.keys[k]
        if key not in self.shadow.rounded:
            m = self.shadow.cycle(*key)[0]
            self.shadow.rounded[key] = (_fl(m.a), _fl(m.b))
        t, s = self.shadow.rounded[key]
        if type(x[0]) is Fl and type(x[1]) is Fl:
            return _amap(t, s, x)
        return Aff(t + s * x.a, s * x.b)

    def time(self, k: int) -> Aff:
        """The exact time of the first onset in cycle k (0-based)."""
        return _compose(self.shadow.cycle(*self.keys[k])[2], self.state(k))

    def form(self, k: int, prot: bool):
        """(prefix, exact probe point or None) -> the exact form of the comparison after
        ``prefix`` in cycle k."""
        return lambda prefix, x=None: self.shadow.form(self.state(k), prot, prefix, x)

    def values(self, k: int, onset: bool):
        """() -> the exact (slope, intercept, first onset time) after k cycles."""

        def get():
            st = self.state(k)
            return st.b, st.a, self.time(k - 1) if k and onset else None

        return get


# Bounds of a state carried through cycles grow geometrically: the cancellation that makes
# an exact cycle map contract (or keep) the state is invisible to error propagation. Above
# this bound a guarded state is recomputed from the previous one by the exact cycle map
# (rounded). It sits far below TOL: with bounds near TOL (2**-40 ~ 1e-12) the tolerance
# tests of a slowly converging M3 state were too close to call for many cycles in a row,
# each one settled on the exact states (2-3x slower than re-anchoring every few cycles).
_REANCHOR = 2.0**-50


def _may_be_zero(d) -> bool:
    """A guarded delta (an enclosure) that may be 0: only the exact states can tell."""
    return d != math.inf and not d.v > _SAFETY * d.e


_SKIPPED = object()  # the onset time of a cycle skipped in closed form (``_skip``)


def _probe(g, segs, x, lo, hi, prot, n, detect, max_events, tie=None, shadow=None):
    """The piece to the right of ``x`` and the form that ends it (``Oracle.hi_form``).
    shadow: the guarded walk's ``_Shadow`` (exact ties and zero tests), None otherwise."""
    exact = _exact_semantics(g)
    orc = Oracle(x, lo, hi, 0.0 if exact else 64 * np.finfo(float).eps, tie)
    if shadow is not None:
        orc.spent = shadow.spent  # one budget for the whole walk
    chain = _Chain(shadow) if shadow is not None else None
    states = [(Aff(x * 0, x * 0 + 1), prot)]
    seqs: list[tuple[str, ...]] = []
    onsets_hist: list[int] = []
    times: list[Aff | None] = []
    status, n_it, q, out = "none", -1, 0, None
    prev_delta = math.inf

    def equal(d, exact_equal: Callable[[], bool]) -> bool:
        """A zero test: exact (exact and guarded arithmetic), to TOL in plain floats."""
        if chain is not None:
            return _may_be_zero(d) and exact_equal()
        return d <= (0 if exact else TOL)

    def within(p: int, tol: float, d) -> bool:
        """The delta ``d`` of the new state to the one p cycles back is <= ``tol``, as the
        exact computation rounds it (``_delta``). Guarded floats: decided on the enclosure,
        else on the exact states over the exact interval of the piece so far."""
        if chain is None:
            return d <= tol
        try:
            return d <= tol
        except Undecided:
            lo_x, hi_x = orc.exact_bounds()
            k = len(states)
            dx = chain.state(k) - chain.state(k - p)
            return float(max(abs(dx.at(lo_x)), abs(dx.at(hi_x)))) <= tol

    def back(p: int, d=None) -> bool:
        """The new state (after k cycles) equals the one p cycles back: exactly for p = 1
        (Sigma^(l+1) = Sigma^l; plain floats: delta 0), to TOL for a period p >= 2 in every
        arithmetic (a periodic limit, as "limit" is for p = 1)."""
        d = _delta(new, states[-p], orc.lo, orc.hi) if d is None else d
        if p > 1:
            return within(p, TOL, d)
        k = len(states)
        if chain is None:
            return d == 0
        return _may_be_zero(d) and new[1] == states[-1][1] and chain.state(k) == chain.state(k - 1)

    run, next_try, fails, k = 0, jump.RUN, 0, 0
    while k < n:
        n0 = orc.n0 = len(orc.trace)
        if chain is not None:
            orc.exact_form = chain.form(k, states[-1][1])
        out = one_cycle(g, segs, states[-1][0], states[-1][1], orc, max_events, corners=False)
        seqs.append(out.labels)
        onsets_hist.append(len(out.onsets))
        times.append(out.onsets[0].t if len(out.onsets) == 1 else None)
        new = (out.x, out.prot)
        if chain is not None:
            chain.keys.append((states[-1][1], tuple(orc.trace[n0:])))
            run = run + 1 if len(chain.keys) > 1 and chain.keys[-1] == chain.keys[-2] else 1
            if max(out.x.a.e, out.x.b.e) > _REANCHOR:
                new = (chain.step(k, states[-1][0]), out.prot)
        delta = _delta(new, states[-1], orc.lo, orc.hi)
        if back(1, delta) or (not exact and delta <= TOL and prev_delta > 1e-9):
            status, n_it = "finite", k
            break
        if detect and within(1, TOL, delta):
            status, n_it = "limit", k
            break
        # a fixed point with a multiplier near -1 returns to within TOL of its state two
        # cycles back long before one cycle back: only a clear period-1 motion is periodic
        if detect and not within(1, 1e-6, delta):
            p = next((p for p in range(2, min(8, len(states)) + 1) if back(p)), None)
            if p is not None:
                status, n_it, q = "periodic", p, sum(onsets_hist[-p:])
                break
        prev_delta = delta
        states.append(new)
        k += 1
        if JUMP and chain is not None and detect and run >= jump.RUN and k >= next_try:
            m = _skip(chain, orc, states, seqs, onsets_hist, times, out, run, n - 1 - k)
            k += m
            fails = 0 if m else fails + 1
            next_try = k + 2 ** min(fails, 4)  # failed tries wait longer and longer
    if not detect and status == "none":
        status, n_it = "finite" if n == 0 else "none", n
    if chain is not None:
        orc.settle()
    xs, prot_n = new if out is not None else states[-1]
    first = out.onsets[0].t if out is not None and out.onsets else None
    chat = out is not None and any(o.chatter for o in out.onsets)

    def same_time(i: int) -> bool:  # the onset of cycle i is that of the last cycle
        if times[i] is _SKIPPED:
            return chain.time(i) == chain.time(len(times) - 1)
        d = _delta((times[i], 0), (times[-1], 0), orc.lo, orc.hi)
        return equal(d, lambda: chain.time(i) == chain.time(len(times) - 1))

    phase_l = -1
    if status == "finite" and times and times[-1] is not None:
        phase_l = len(times) - 1
        while phase_l > 0 and times[phase_l - 1] is not None and same_time(phase_l - 1):
            phase_l -= 1
    pc = Piece(
        orc.lo, orc.hi, xs.b, xs.a, prot_n, tuple(seqs),
        len(out.onsets) if out is not None else 0, first, chat, status, n_it, q, len(seqs),
        phase_l, None, None if chain is None else chain.values(len(seqs), first is not None),
    )  # fmt: skip
    return pc, orc.hi_form


def _skip(
    chain: _Chain, orc: Oracle, states, seqs, onsets_hist, times, out, run: int, m_max: int
) -> int:
    """Skip the next cycles of a guarded probe where ``jump.skippable`` proves that they
    repeat the last cycle's decision path at the probe point and pass every status test;
    append what running them would have. Returns the number skipped (0: none proved).

    States come from the exact cycle map rounded (as re-anchoring computes them); labels,
    onset counts and signs are the path's, so the ordinals and prefixes of later forms stay
    those of the iteration; the piece's ends move as the skipped comparisons move them
    (``_skipped_roots``)."""
    key = chain.keys[-1]
    if states[-1][1] != key[0]:
        return 0  # the cycle changed colour: the next one is on another path
    past = tuple(_at(st, orc.x) for st, _ in states[-2:-9:-1])  # 1..7 cycles back
    m = jump.skippable(chain.shadow, key, _at(states[-1][0], orc.x), past, run, m_max, TOL)
    if not m:
        return 0
    k0 = len(chain.keys)
    chain.keys.extend([key] * m)
    t, s = chain.shadow.rounded[key]  # as _Chain.step: y -> t + s y, the same roundings
    x, prot = states[-1]
    for _ in range(m):
        x = _amap(t, s, x)
        states.append((x, prot))
    _skipped_roots(chain, orc, states, key, k0, m)
    seqs.extend([out.labels] * m)
    onsets_hist.extend([len(out.onsets)] * m)
    # no onset-time form is built for a skipped cycle; phase_l's walk back, should it reach
    # one, decides it on the chain's exact times (as iterating's fallback does)
    times.extend([_SKIPPED if len(out.onsets) == 1 else None] * m)
    return m


def _skipped_roots(chain: _Chain, orc: Oracle, states, key, k0: int, m: int) -> None:
    """Extend the oracle's trace over the m skipped cycles k0.. and let their comparisons
    move the piece's ends. On one path with s > 0 (the only one skipped; ``jump``) the root
    (in x0) of each comparison is monotone in the cycle, so the roots that can end the piece
    are those of the first and the last skipped cycle: those comparisons are decided by the
    oracle itself (in floats, or exactly when
    too close to call), with the ordinals and prefixes they have in the iteration; the
    others only extend the trace, as do comparisons that do not depend on the state (d = 0:
    no root, the recorded sign)."""
    signs, prot = key[1], key[0]
    forms = jump.path_forms(chain.shadow, key)[0]
    ends = {0, m - 1}
    for i in range(m):
        if i not in ends:
            orc.trace.extend(signs)
            continue
        y, k = states[k0 + i][0], k0 + i  # the state cycle k starts from
        orc.n0 = len(orc.trace)
        orc.exact_form = chain.form(k, prot)
        for c, d, sg in forms:
            if d.v == 0.0 and d.e == 0.0:
                orc.trace.append(sg)
                continue
            orc.n = len(orc.trace)
            if orc.sign(_amap(c, d, y)) != sg:
                raise AssertionError("a skipped cycle left the path it was proved to keep")
    orc.n = len(orc.trace)


def _same(a: Piece, b: Piece) -> bool:
    """Adjacent pieces that are one: the same branches, status and map (to TOL)."""
    if not (
        a.protracting == b.protracting and a.sequence == b.sequence and a.onsets == b.onsets
        and a.status == b.status and (a.l == b.l or a.status == "limit")
        and a.phase_l == b.phase_l and a.chatter == b.chatter
    ):  # fmt: skip
        return False
    va, vb = (a.slope, a.intercept, a.onset_time), (b.slope, b.intercept, b.onset_time)
    try:
        return _same_map(va, vb)
    except Undecided:
        if a.exact is None:
            raise
        return _same_map(a.exact(), b.exact())  # guarded: the exact maps decide


def _same_map(va, vb) -> bool:
    def eq(u, v):  # (u == v implies it: the same test in every arithmetic)
        return abs(u - v) <= TOL * (1 + abs(u))

    (sa, ia, ta), (sb, ib, tb) = va, vb
    same_t = (ta is None) == (tb is None) and (ta is None or (eq(ta.a, tb.a) and eq(ta.b, tb.b)))
    return eq(sa, sb) and eq(ia, ib) and same_t


def _walk(g: Geometry, prot: bool, n: int, detect: bool, max_events: int, max_pieces: int):
    """All pieces of the ``n``-cycle propagation of start color ``prot`` over [IPEP, IAEP]."""
    # the number type is part of the key: a float and its Fraction compare (and hash) equal
    return _walk_cached(type(g.vbar), g, prot, n, detect, max_events, max_pieces)


@functools.lru_cache(maxsize=256)
def _walk_cached(kind, g: Geometry, prot: bool, n: int, detect: bool, max_events: int,
                 max_pieces: int):  # fmt: skip
    segs = g.segments()
    exact = _exact_semantics(g)
    shadow = _shadow(g, max_events) if type(g.vbar) is Fl else None
    lo, hi = min(g.ipep, g.iaep), max(g.ipep, g.iaep)
    pieces: list[Piece] = []
    x, tie = lo, None
    while x < hi:
        if len(pieces) >= max_pieces:
            pieces.append(Piece(x, hi, math.nan, math.nan, False, (), 0, None, False,
                                "none", -1, 0, 0))  # fmt: skip
            break
        pc, nxt_tie = _probe(g, segs, x, lo, hi, prot, n, detect, max_events, tie, shadow)
        nxt = pc.hi if pc.hi > x else math.nextafter(float(x), math.inf)
        pc = dataclasses.replace(pc, lo=x, hi=nxt, lo_form=tie)
        tie = nxt_tie
        if pieces and not exact and nxt - x < MICRO:
            # a float artefact: two roots of one breakpoint an ulp apart; in exact arithmetic
            # this interval is a single point, so it carries no measure and no piece
            pieces[-1] = dataclasses.replace(pieces[-1], hi=nxt)
            x = nxt
            continue
        if pieces and _same(pieces[-1], pc):
            # limit pieces differ only in their iterations to TOL: keep the largest
            prev = pieces.pop()
            pc = dataclasses.replace(pc, lo=prev.lo, l=max(pc.l, prev.l), lo_form=prev.lo_form)
        pieces.append(pc)
        x = nxt
    return tuple(pieces)


class PiecewiseMap:
    """A colored piecewise-linear map of start positions (Sigma^n, Sigma*, ...).

    pieces: tuple of ``Piece`` in increasing x, covering [IPEP, IAEP]. arithmetic: what
    decided its branches: "exact" (``Fraction``), "guarded" (guarded floats), "exact
    fallback" (float inputs, some comparison too close for floats: redone in rationals) or
    "float" (plain tolerance-based floats, ``arithmetic="float"``).
    """

    def __init__(self, pieces, g: Geometry, start: str, n: int | None,
                 arithmetic: str | None = None):  # fmt: skip
        self.pieces, self.geometry, self.start, self.n = pieces, g, start, n
        self.arithmetic = arithmetic or _kind(g)

    @property
    def breakpoints(self) -> np.ndarray:
        """(pieces + 1,) float: the ends of the pieces, IPEP first and IAEP last."""
        return np.array([float(p.lo) for p in self.pieces] + [float(self.pieces[-1].hi)])

    @property
    def slopes(self) -> np.ndarray:
        return np.array([float(p.slope) for p in self.pieces])

    @property
    def intercepts(self) -> np.ndarray:
        return np.array([float(p.intercept) for p in self.pieces])

    @property
    def colors(self) -> np.ndarray:
        """(pieces,) bool: True where the image is protracting (gray)."""
        return np.array([p.protracting for p in self.pieces])

    @property
    def sequences(self) -> list[tuple[tuple[str, ...], ...]]:
        return [p.sequence for p in self.pieces]

    def index(self, x) -> np.ndarray:
        """Piece index of every x (right-continuous), -1 outside [IPEP, IAEP]."""
        x = np.asarray(x, float)
        edges = self.breakpoints
        i = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, len(self.pieces) - 1)
        return np.where((x >= edges[0]) & (x <= edges[-1]), i, -1)

    def gather(self, idx: np.ndarray, values, fill) -> np.ndarray:
        """Per-piece ``values`` ((pieces,), one per piece) at piece indices ``idx`` (``index``:
        any shape, -1 outside the domain, which gets ``fill``): an array of idx's shape, 0-d
        included (as ``_field`` gives)."""
        return np.asarray(np.array([*values, fill])[idx])

    def _field(self, x, get: Callable[[Piece, np.ndarray], np.ndarray], fill):
        x = np.asarray(x, float)
        idx = self.index(x)
        out = np.full(x.shape, fill, dtype=np.asarray(fill).dtype)
        for i, p in enumerate(self.pieces):
            sel = idx == i
            if np.any(sel):
                out[sel] = get(p, x[sel])
        return out

    def __call__(self, x) -> tuple[np.ndarray, np.ndarray]:
        """(x1, protracting): image position and color, float and bool arrays like x."""
        x1 = self._field(x, lambda p, v: float(p.slope) * v + float(p.intercept), np.nan)
        col = self._field(x, lambda p, v: p.protracting, False)
        return x1, col

    def __len__(self) -> int:
        return len(self.pieces)

    def __repr__(self) -> str:
        return f"PiecewiseMap({self.start}, n={self.n}, {len(self.pieces)} pieces)"


def _kind(g: Geometry) -> str:
    return {Fraction: "exact", Fl: "guarded"}.get(type(g.vbar), "float")


def _decided(mechanism, vbar, alpha, geom: dict, arithmetic: str, walk: Callable):
    """(geometry, pieces, arithmetic) of ``walk(geometry)``, its branches decided as exact
    arithmetic on the same inputs decides them.

    Fraction or Fl inputs, or ``arithmetic="float"``: computed as they are. Plain floats:
    in guarded floats (``cycle.Fl``) from the same floats, and when a comparison is too close
    to call in floats, again in ``Fraction(float)`` of every input (geometry keywords
    included: every float is a dyadic rational); the pieces come back with float numbers.
    """
    if arithmetic not in ARITHMETIC:
        raise ValueError(f"arithmetic must be one of {ARITHMETIC}, got {arithmetic!r}")
    g = geometry(mechanism, vbar, alpha, **geom)  # validates; the float geometry returned
    if arithmetic == "float" or type(g.vbar) is not float:
        return g, walk(g), _kind(g)
    full = {**_GEOM, **geom}
    alphas = alpha if isinstance(alpha, tuple | list) else (alpha,)
    for kind, name in ((Fl, "guarded"), (Fraction, "exact fallback")):
        try:
            ga = geometry(mechanism, kind(float(vbar)), tuple(kind(float(a)) for a in alphas),
                          **{k: kind(float(v)) for k, v in full.items()})  # fmt: skip
            return g, _as_floats(walk(ga)), name
        except TooCostly:
            break  # the rationals would take as long: say so, and give the float walk
        except Undecided:
            continue
    else:
        raise AssertionError("exact arithmetic is never Undecided")
    warnings.warn(
        f"theory: M{mechanism} at vbar={float(vbar)!r}, alpha={alpha!r}: the float errors are "
        f"as large as the quantities decided (exact work over {EXACT_BUDGET:.0e} bits); "
        "the result is the plain float walk, whose branches may differ from exact "
        "arithmetic (PiecewiseMap.arithmetic == 'float (exact too costly)')",
        PrecisionWarning, stacklevel=3)  # fmt: skip
    return g, walk(g), "float (exact too costly)"


class PrecisionWarning(UserWarning):
    """A theory result that could not be decided as exact arithmetic decides it."""


def _as_floats(pieces) -> tuple[Piece, ...]:
    """Pieces of a guarded or exact walk with the float numbers of a float walk. A guarded
    breakpoint becomes its exact value rounded (the root of the form that ended the piece
    before): within its error bound it may sit on the wrong side of a float start position
    (often a round one such as -0.5), and ``index`` would give that start the wrong piece."""

    def aff(t):
        return None if t is None else Aff(float(t.a), float(t.b))

    def end(v, form):
        return float(_root(form)) if type(v) is Fl and v.e > 0 and form is not None else float(v)

    los = [end(p.lo, p.lo_form) for p in pieces]
    his = los[1:] + [float(pieces[-1].hi)]
    return tuple(dataclasses.replace(
        p, lo=lo, hi=hi, slope=float(p.slope), intercept=float(p.intercept),
        onset_time=aff(p.onset_time), lo_form=None, exact=None)
        for p, lo, hi in zip(pieces, los, his, strict=True))  # fmt: skip


def iterate(mechanism, vbar, alpha, start: str, n: int, *, max_events: int = 64,
            max_pieces: int = 4096, arithmetic: str = "guarded",
            **geom) -> PiecewiseMap:  # fmt: skip
    """Sigma^n (the state of L2 after n cycles of L1) for start color ``start``; colors of
    the intermediate cycles are interleaved exactly as in sect. 3 (each cycle applies Sigma_p
    or Sigma_r according to the color reached). Geometry keywords: iaep, ipep, c, vp.
    Float inputs decide every branch as exact arithmetic does (``_decided``; ``arithmetic``
    = "float" for the plain, tolerance-based float walk)."""
    prot = _start(start)

    def walk(g):
        return _walk(g, prot, n, False, max_events, max_pieces)

    g, pieces, how = _decided(mechanism, vbar, alpha, geom, arithmetic, walk)
    return PiecewiseMap(pieces, g, start, n, how)


def first_return(mechanism, vbar, alpha, start: str, **kw) -> PiecewiseMap:
    """The first return map Sigma_p (start = "protraction") or Sigma_r (sect. 3)."""
    return iterate(mechanism, vbar, alpha, start, 1, **kw)


def onset_phase(ta, tb, x, T1: float) -> np.ndarray:
    """phi* = ((ta + tb x) / T1) mod 1 of a piece whose repeated cycle's first onset is at
    local time ta + tb x (floats; x: start positions): the float operations every phase of
    a piece is computed with (``Asymptotic.phi_star``, the chart's band test)."""
    return np.mod((ta + tb * x) / T1, 1.0)


class Asymptotic(PiecewiseMap):
    """Sigma* with a status per start position (``Piece.status``): the image is the state
    after ``l`` cycles (finite), its limit to TOL (limit) or the state after the cycles run
    (periodic / none)."""

    def status(self, x) -> np.ndarray:
        """(x.shape) str: "finite", "limit", "periodic" or "none"."""
        return self._field(x, lambda p, v: p.status, np.array("none", dtype="<U8"))

    def iterations(self, x, idx: np.ndarray | None = None) -> np.ndarray:
        """Smallest l with Sigma^(l+1)(x) = Sigma^l(x); -1 where it is not reached.
        idx: ``index(x)`` when the caller has it."""
        idx = self.index(x) if idx is None else idx
        return self.gather(idx, [p.l if p.status == "finite" else -1 for p in self.pieces], -1)

    def period(self, x) -> np.ndarray:
        """(p, q): period in L1 cycles and L2 onsets per period where periodic, else (0, 0)."""
        per = self._field(x, lambda p, v: p.l if p.status == "periodic" else 0, 0)
        q = self._field(x, lambda p, v: p.q if p.status == "periodic" else 0, 0)
        return per, q

    def phi_star(self, x, idx: np.ndarray | None = None) -> np.ndarray:
        """Asymptotic relative phase phi* in [0, 1): the onset of L2 in the repeated cycle
        over T1; NaN where that cycle has no onset or several, chatter, or no convergence.
        idx: ``index(x)`` when the caller has it."""
        x = np.asarray(x, float)
        idx = self.index(x) if idx is None else idx
        ok = [p.phase_defined for p in self.pieces]
        t = [p.onset_time if p.phase_defined else Aff(0.0, 0.0) for p in self.pieces]
        ta = self.gather(idx, [float(f.a) for f in t], 0.0)
        tb = self.gather(idx, [float(f.b) for f in t], 0.0)
        x = np.where(idx < 0, 0.0, x)  # outside the domain: no 0 * inf (a NaN, and a warning)
        phi = onset_phase(ta, tb, x, float(self.geometry.T1))
        return np.where(self.gather(idx, ok, False), phi, np.nan)

    def density(self) -> Density:
        """p(phi*) of this Sigma* (``theory.density``)."""
        g = self.geometry
        D, T1 = float(g.D), float(g.T1)
        cont, atoms, undefined = [], [], 0.0
        for p in self.pieces:
            lo, hi = float(p.lo), float(p.hi)
            m = (hi - lo) / D
            if not p.phase_defined:
                undefined += m
                continue
            # interior onsets lie in [0, T1); an end of the piece may sit on T1 itself, so
            # the ends are clipped to [0, 1], not wrapped (a wrap would flip the interval)
            f0, f1 = np.clip([float(p.onset_time.at(v)) / T1 for v in (p.lo, p.hi)], 0.0, 1.0)
            if abs(f1 - f0) <= TOL:
                atoms.append((0.5 * (f0 + f1), m))
            else:
                cont.append((min(f0, f1), max(f0, f1), m))
        return Density(np.array(cont).reshape(-1, 3), _join_atoms(atoms), undefined)


def asymptotic(mechanism, vbar, alpha, start: str, *, n_max: int = 400, max_events: int = 64,
               max_pieces: int = 4096, arithmetic: str = "guarded",
               **geom) -> Asymptotic:  # fmt: skip
    """Iterate until every piece is fixed (finite), converged to TOL (limit), periodic (period
    <= 8) or ``n_max`` cycles have run. Float inputs decide every branch as exact arithmetic
    does (``iterate``)."""
    prot = _start(start)

    def walk(g):
        return _walk(g, prot, n_max, True, max_events, max_pieces)

    g, pieces, how = _decided(mechanism, vbar, alpha, geom, arithmetic, walk)
    return Asymptotic(pieces, g, start, None, how)


def iterations(mechanism, vbar, alpha, start: str, **kw) -> Callable[[np.ndarray], np.ndarray]:
    """x -> smallest n with Sigma^(n+1)(x) = Sigma^n(x) (-1 where none is found)."""
    return asymptotic(mechanism, vbar, alpha, start, **kw).iterations


def phi_star(mechanism, vbar, alpha, start: str, **kw) -> Callable[[np.ndarray], np.ndarray]:
    """x -> asymptotic relative phase phi*(x) in [0, 1), NaN where undefined (eq. 10)."""
    return asymptotic(mechanism, vbar, alpha, start, **kw).phi_star


@dataclasses.dataclass(frozen=True)
class Density:
    """Theoretical p(phi*) for start positions uniform on [IPEP, IAEP] (eq. 11's general form).

    continuous: (k, 3) float rows (phi_lo, phi_hi, mass): mass spread uniformly over
        [phi_lo, phi_hi], i.e. height ``mass / (phi_hi - phi_lo) = (1/D) |dx/dphi|`` there.
    atoms: (m, 2) float rows (phi, mass): point masses, from pieces on which phi* is constant
        (a whole interval of start positions focused onto one phase).
    undefined: mass of start positions whose phi* is undefined (NaN).
    Masses are fractions of D and sum to 1 with ``undefined``.
    """

    continuous: np.ndarray
    atoms: np.ndarray
    undefined: float

    def pdf(self, phi) -> np.ndarray:
        """The continuous part's density at ``phi`` (atoms excluded), per unit phase."""
        phi = np.asarray(phi, float)
        out = np.zeros(phi.shape)
        for lo, hi, m in self.continuous:
            out += np.where((phi >= lo) & (phi < hi), m / (hi - lo), 0.0)
        return out

    def binned(self, bin_width: float) -> np.ndarray:
        """Density per bin (edges ``reduce.bin_edges``), normalised like a sweep's: ``sum *
        bin_width = 1`` over the defined mass (all zeros when nothing is defined)."""
        from legjax.cube.reduce import bin_edges

        edges = bin_edges(bin_width)
        mass = np.zeros(len(edges) - 1)
        for lo, hi, m in self.continuous:
            cover = np.clip(np.minimum(edges[1:], hi) - np.maximum(edges[:-1], lo), 0, None)
            mass += m * cover / (hi - lo)
        for phi, m in self.atoms:
            i = min(int(np.searchsorted(edges, phi, side="right")) - 1, len(mass) - 1)
            mass[i] += m
        total = mass.sum()
        return mass / (total * bin_width) if total > 0 else mass


def density(mechanism, vbar, alpha, start: str, **kw) -> Density:
    """p(phi*) by the change of variables (1/D) sum |dx_i/dphi_i| over the pieces of phi*,
    exact per piece; pieces with constant phi* become atoms (``Density``)."""
    return asymptotic(mechanism, vbar, alpha, start, **kw).density()


def _join_atoms(atoms) -> np.ndarray:
    """One atom per distinct phase (within 1e-9): the pieces of one focusing interval often
    differ only in their sequences of intersections."""
    out: list[list[float]] = []
    for phi, m in sorted(atoms):
        if out and phi - out[-1][0] <= 1e-9:
            w = out[-1][1] + m
            out[-1] = [(out[-1][0] * out[-1][1] + phi * m) / w if w > 0 else phi, w]
        else:
            out.append([phi, m])
    return np.array(out).reshape(-1, 2)


def classify(left: float, right: float) -> str:
    """Stability of a fixed point from its one-sided multipliers (slopes of the map on each
    side): "stable" (both |m| < 1), "unstable" (both > 1, or neutral on one side and repelling
    on the other), "neutral" (both 1), "half-stable" (attracting on one side only)."""
    m = sorted((abs(left), abs(right)))
    one = [abs(v - 1) <= 1e-9 for v in m]
    if all(one):
        return "neutral"
    if m[1] < 1 and not one[1]:
        return "stable"
    if m[0] > 1 and not one[0]:
        return "unstable"
    if m[0] < 1 and not one[0]:
        return "half-stable"
    return "unstable"


@dataclasses.dataclass(frozen=True)
class FixedSet:
    """A fixed point (lo == hi) or a continuum [lo, hi] of fixed points of Sigma^period in
    color ``protracting``, with the one-sided multipliers at its ends and a classification.

    A continuum is neutral inside; ``edges`` classifies each of its end points, which is where
    M3's half-stable edge (sect. 5) shows up: multiplier 1 on the side of the continuum and the
    slope of the neighbouring piece on the other side (None when the map jumps there).
    """

    lo: float
    hi: float
    protracting: bool
    period: int
    left: float | None
    right: float | None
    classification: str
    edges: tuple[tuple[float, str], ...]


def fixed_points(mechanism, vbar, alpha, *, period: int = 1, **kw) -> list[FixedSet]:
    """Fixed sets of Sigma^period over both colors (period 1: fixed points of Sigma; period p:
    points of p-cycles, including those of lower periods dividing p)."""
    out: list[FixedSet] = []
    for start in STARTS:
        m = iterate(mechanism, vbar, alpha, start, period, **kw)
        prot = start == "protraction"
        ps = m.pieces
        for i, p in enumerate(ps):
            if p.protracting != prot or not math.isfinite(float(p.slope)):
                continue
            s, b, lo, hi = float(p.slope), float(p.intercept), float(p.lo), float(p.hi)
            if abs(s - 1) <= 1e-12 and abs(b) <= 1e-12 * (1 + abs(lo)):
                out.append(_continuum(ps, i, prot, period))
            elif s != 1:
                xs = b / (1 - s)
                if lo - 1e-12 <= xs <= hi + 1e-12:
                    left = _side(ps, i, xs, -1) if abs(xs - lo) <= 1e-12 else s
                    right = _side(ps, i, xs, +1) if abs(xs - hi) <= 1e-12 else s
                    out.append(FixedSet(xs, xs, prot, period, left, right, "", ()))
    merged = _merge(_isolated(out, m.geometry))
    edges = [(e[0], s.protracting) for s in merged if s.lo < s.hi for e in s.edges]
    # an isolated fixed point at the end of a continuum is that continuum's edge
    return [s for s in merged if s.lo < s.hi or not any(
        abs(s.lo - x) <= 1e-9 and s.protracting == c for x, c in edges)]  # fmt: skip


def _isolated(sets: list[FixedSet], g: Geometry) -> list[FixedSet]:
    """Isolated points once each, with both sides and their ``local_class``.

    A point on a breakpoint is found from the pieces on both sides, each knowing the other
    side's multiplier only where the map is continuous: the twins merge, each side taken from
    whichever knows it. Classes from ``domain_sides``."""
    out: list[FixedSet] = []
    for s in sets:
        twin = next((i for i, t in enumerate(out) if s.lo == s.hi and t.lo == t.hi
                     and abs(t.lo - s.lo) <= 1e-9 and t.protracting == s.protracting),
                    None)  # fmt: skip
        if twin is not None:
            t = out[twin]
            left = s.left if t.left is None else t.left
            right = s.right if t.right is None else t.right
            out[twin] = dataclasses.replace(t, left=left, right=right)
        else:
            out.append(s)
    for i, s in enumerate(out):
        if s.lo == s.hi:
            out[i] = dataclasses.replace(s, classification=local_class(*domain_sides(s, g))[0])
    return out


def domain_sides(s: FixedSet, g: Geometry) -> tuple[float | None, float | None]:
    """The one-sided multipliers of an isolated point; at IPEP or IAEP the side outside the
    domain (None in ``FixedSet``, as if the map jumped) is the inside one: no start lies
    beyond it."""
    lo, hi = float(min(g.ipep, g.iaep)), float(max(g.ipep, g.iaep))
    left = s.right if s.left is None and s.lo <= lo else s.left
    right = left if s.right is None and s.hi >= hi else s.right
    return left, right


def local_class(left: float | None, right: float | None) -> tuple[str, float]:
    """(class, contraction per cycle) of an isolated fixed point from its one-sided
    multipliers (None: Sigma jumps on that side).

    Unlike ``classify``, which reads |multipliers| only, this keeps the orientation: a
    negative multiplier maps one side onto the other, so the point attracts iff the two-cycle
    multiplier ``left * right`` is below 1 in size (rate: its square root), and a side with a
    negative multiplier opposite a jump is thrown across the jump (not attracting). A positive
    multiplier below 1 next to a jump attracts from its side only ("half-stable"). Mixed signs:
    the negative side lands on the positive one, whose multiplier decides.
    """
    if left is None and right is None:
        return "unstable", math.nan
    if left is None or right is None:
        m = right if left is None else left
        if 0 <= m < 1:
            return "half-stable", m
        return ("neutral" if m == 1 else "unstable"), abs(m)
    if left < 0 and right < 0:
        r = math.sqrt(left * right)
    else:  # both >= 0, or mixed: the non-negative side, where every orbit ends, decides
        r = max(left, right)
        if min(left, right) == 1 and r == 1:
            return "neutral", 1.0
    if r < 1:
        return "stable", r
    return ("neutral" if r == 1 else "unstable"), r


def _side(ps, i, x, step) -> float | None:
    """Slope of the neighbouring piece if the map is continuous at x (same color, same value),
    else None (a jump: no multiplier on that side)."""
    j = i + step
    if not 0 <= j < len(ps):
        return None
    p, q = ps[i], ps[j]
    vp = float(p.slope) * x + float(p.intercept)
    vq = float(q.slope) * x + float(q.intercept)
    if p.protracting != q.protracting or abs(vp - vq) > 1e-9:
        return None
    return float(q.slope)


def _continuum(ps, i, prot, period) -> FixedSet:
    p = ps[i]
    lo, hi = float(p.lo), float(p.hi)
    edges = []
    for x, step in ((lo, -1), (hi, +1)):
        other = _side(ps, i, x, step)
        edges.append((x, "neutral" if other is None else classify(1.0, other)))
    return FixedSet(lo, hi, prot, period, 1.0, 1.0, "neutral", tuple(edges))


def _merge(sets: list[FixedSet]) -> list[FixedSet]:
    """Join adjacent continua of one color (pieces split by a change of sequence only)."""
    out: list[FixedSet] = []
    for s in sets:
        if (
            out
            and s.classification == out[-1].classification == "neutral"
            and s.edges
            and out[-1].edges  # continua only: a point of multiplier -1 has none
            and (s.protracting == out[-1].protracting and abs(s.lo - out[-1].hi) <= 1e-12)
        ):
            out[-1] = dataclasses.replace(out[-1], hi=s.hi, edges=(out[-1].edges[0], s.edges[1]))
        else:
            out.append(s)
    return out


def trajectory(mechanism, vbar, alpha, start: str, x0: float, cycles: int = 2, *,
               max_events: int = 64, **geom) -> dict[str, np.ndarray]:  # fmt: skip
    """Path of L2 from ``(x0, start)`` over ``cycles`` sender cycles, for Fig. 3A.

    Returns {"t": (k,), "x": (k,)} the corners of L2's piecewise-linear path (time from the
    first onset of L1, config time units), and {"pep_t", "pep"}: PEP_2(t) as a polyline with
    its vertical jumps; onsets as {"onset_t"}.

    Computed in rationals (``Fraction`` of every input: the decisions exact arithmetic makes,
    as ``iterate`` and the engines', e.g. the tie of M1 above D, where L2 reaches the IPEP
    exactly at T1); the outputs are floats.
    """
    geometry(mechanism, vbar, alpha, **geom)  # validates
    alphas = alpha if isinstance(alpha, tuple | list) else (alpha,)
    q = lambda v: v if isinstance(v, Fraction) else Fraction(float(v))  # noqa: E731
    g = geometry(mechanism, q(vbar), tuple(q(a) for a in alphas),
                 **{k: q(v) for k, v in {**_GEOM, **geom}.items()})  # fmt: skip
    segs = g.segments()
    x, prot = Aff(q(x0), Fraction(0)), _start(start)
    ts, xs, on = [], [], []
    T1 = float(g.T1)
    for k in range(cycles):
        orc = Oracle(q(x0), -math.inf, math.inf, 0.0)
        out = one_cycle(g, segs, x, prot, orc, max_events)
        for t, v in out.path:
            ts.append(k * T1 + float(t.a))
            xs.append(float(v.a))
        on += [k * T1 + float(o.t.a) for o in out.onsets]
        x, prot = out.x, out.prot
    pt, pv = [], []
    for k in range(cycles):
        for sg in segs:
            pt += [k * T1 + float(sg.ts), k * T1 + float(sg.te)]
            pv += [float(sg.p0), float(sg.p0 + sg.slope * (sg.te - sg.ts))]
    return {"t": np.array(ts), "x": np.array(xs), "onset_t": np.array(on),
            "pep_t": np.array(pt), "pep": np.array(pv)}  # fmt: skip
