"""Network Poincare return maps and their attracting phase states (issue 17, item 2).

The section is the state just after all switches at an onset of the reference leg that
follows a retraction of positive length (``docs/exact-network-spec.md``: a non-chatter
onset; a switch back within one instant is chatter). The section state is

- the *coordinates* ``s`` (n,): the position of every leg but the reference, the reference's
  own position when some coupling acts on it (its PEP, hence its onset position, then depends
  on the others), and the age ``t - tsw`` of every retracting M2-duration sender;
- the discrete *key*: velocity flags, M2 window flags of retracting M2 senders, pins and the
  active M2-duration entries.

Between two sections the dynamics follow one sequence of events (a *piece*), along which every
event time and position is affine in ``s``: the return map is ``s' = A s + b`` on the piece.
``_Walk`` runs the event loop of the spec (the rules of ``legjax.engine.exact_network``,
re-implemented here on dual numbers: every continuous quantity is a row ``[value, d/ds_1,
..., d/ds_n]``). Every operation of the loop is affine (divisions are by closing speeds, which
are constants on a piece), so the gradient part *is* the piece's matrix ``A``, exactly up to
float rounding; with ``fractions.Fraction`` numbers (``exact=True``) it is exact.

States are found from many starts (the Fig. 2 protocol's random initial states) by iterating
the map; a start that enters a piece (or a cycle of p pieces) twice in a row jumps to the
solution of ``(I - A) s = b`` of that piece, kept if it lies in the piece (the map evaluated
there takes the same event sequence and returns to it). Unstable states are never reached by
iteration: every piece visited by any start is solved the same way. Classes reuse
``returnmap.classify`` on one-sided multipliers along the eigenvectors of ``A``.
"""

from __future__ import annotations

import math
from fractions import Fraction
from typing import NamedTuple

import numpy as np

from legjax.network import CHANNELS
from legjax.theory.returnmap import classify

_ABOVE, _INSIDE, _BELOW = 0, 1, 2  # M2 window flag (as the exact network engine)
_FREE, _CHAT, _BUDGET = 0, 1, 2  # pin kinds
_M4, _M2T = CHANNELS.index("M4"), CHANNELS.index("M2T")
_LONG_AGO = -1e300  # switch time of a protracting leg (the engine's "long ago")
CLASSES = ("stable", "half-stable", "neutral", "unstable")
ATTRACTING = ("stable", "half-stable", "neutral")
SAME = 1e-9  # two section states closer than this (max norm) are one
EPS_SIDE = 1e-7  # step of the one-sided multipliers (well inside a piece, far above rounding)
MAX_PERIOD = 16  # longest periodic orbit looked for (returns of the reference)


class System(NamedTuple):
    """A network at one speed: legs (L,), reference index, coupling tensor alpha (K, L, L)
    (``Network.tensor``), M2-duration entries ``((j, i, duration), ...)`` and the model
    constants (positions in config units, speeds per time unit)."""

    legs: tuple[str, ...]
    ref: int
    vbar: float
    alpha: np.ndarray
    durations: tuple[tuple[int, int, float], ...] = ()
    vp: float = 1.0
    iaep: float = 1.0
    ipep: float = -1.0
    c: float = 0.1
    max_events: int = 64


class Return(NamedTuple):
    """One return of the map from a section (all numbers float).

    key_in, key_out: discrete keys. s: (n,) start coordinates; s1: (n,) image. A: (n, n),
    b: (n,) the piece (s1 = A s + b). period: return time (time units). onsets: per leg the
    onset times in the cycle (an onset at the closing instant counts, at time ``period``).
    chatter: chatter events in the cycle. sig: the event sequence (hashable: the piece).
    """

    key_in: tuple
    key_out: tuple
    s: np.ndarray
    s1: np.ndarray
    A: np.ndarray
    b: np.ndarray
    period: float
    onsets: tuple[tuple[float, ...], ...]
    chatter: int
    sig: tuple


class State(NamedTuple):
    """One phase state of the return map (a fixed point, a point of a neutral continuum, or a
    periodic orbit of ``period`` returns).

    classification: "stable", "half-stable", "neutral" or "unstable". multipliers: (n,)
    complex eigenvalues of the p-return's matrix, largest modulus first. sides: per real
    eigenvector the one-sided multipliers (left, right; None where the map jumps).
    basin: fraction of the starts that reach it (0 for states found by solving). phases:
    (P,) relative phase of each phased leg (``phased``), onset time over the reference cycle's
    own length, NaN where a leg has no onset or several in that cycle (``multi`` names
    those with several); exact where the orbit reaches its state, within about SAME where
    it converges geometrically onto a piece's edge (a half-stable point, a tie).
    s: (n,) section coordinates (``coords``), prot: (L,) velocity flags.
    period_time: time of the p returns. continuum: True when a multiplier is 1 (the state is
    one point of a set of fixed points). key: the discrete key of the section ``s``.
    """

    classification: str
    period: int
    multipliers: np.ndarray
    sides: tuple
    basin: float
    phases: np.ndarray
    phased: tuple[str, ...]
    multi: tuple[str, ...]
    s: np.ndarray
    coords: tuple[str, ...]
    prot: tuple[bool, ...]
    period_time: float
    continuum: bool
    key: tuple = ()


def system(cfg, vbar: float, scale: float | None = None) -> System:
    """The ``System`` of a validated config at speed ``vbar``; ``scale`` is the sweep.alpha
    factor of a network (default its first), the alpha value of a pair config (default its
    first)."""
    sc = float(cfg.alpha[0] if scale is None else scale)
    common = dict(vp=cfg.vp, iaep=cfg.iaep, ipep=cfg.ipep, c=cfg.c, max_events=cfg.max_events)
    if cfg.network is None:  # the pair preset: L1 -> L2, one mechanism, alpha = sc
        a = np.zeros((len(CHANNELS), 2, 2))
        a[cfg.mechanism - 1, 0, 1] = sc
        return System(("L1", "L2"), 0, float(vbar), a, (), **common)
    net = cfg.network
    a = net.tensor(float(vbar), sc)
    return System(net.legs, net.ref, float(vbar), a, net.durations(), **common)


class _Walk:
    """The spec's event loop on dual numbers, one return at a time (float or Fraction)."""

    def __init__(self, sy: System, exact: bool = False):
        num = (lambda v: Fraction(v) if not isinstance(v, float) else Fraction(str(v))) if exact \
            else float  # fmt: skip
        self.num, self.exact, self.dt = num, exact, (object if exact else np.float64)
        a = np.asarray(sy.alpha, np.float64)
        L = a.shape[1]
        self.L, self.ref, self.me = L, sy.ref, sy.max_events
        self.vp, self.iaep, self.ipep = num(sy.vp), num(sy.iaep), num(sy.ipep)
        self.ur = num(sy.vbar) * self.vp
        self.D = abs(self.iaep - self.ipep)
        self.lo, self.hi = (1 - num(sy.c)) * self.iaep, self.iaep
        conv = np.vectorize(num, otypes=[self.dt])
        self.a = [conv(a[k]) for k in range(a.shape[0])]
        self.a1, self.a2, self.a3 = self.a[0], self.a[1], self.a[2]
        self.a4 = self.a[_M4]
        self.a2t = self.a[_M2T]
        self.has4 = bool(np.any(a[_M4] != 0))
        self.dur = np.full((L, L), None if exact else np.inf, dtype=self.dt)
        self.tmask = np.zeros((L, L), bool)
        for j, i, d in sy.durations:
            self.dur[j, i] = num(d)
            self.tmask[j, i] = a[_M2T, j, i] != 0
        self.m2_send = np.any(a[1] != 0, axis=1) & (sy.c > 0)
        self.senders = np.any(a != 0, axis=0)
        self.tie = 0 if exact else 1e-12
        # coordinates: other legs' positions, the reference's if anything acts on it, ages
        xs = [i for i in range(L) if i != self.ref or np.any(a[:, :, self.ref] != 0)]
        ages = [j for j in range(L) if self.tmask[j].any()]
        self.coords = [("x", i) for i in xs] + [("age", j) for j in ages]
        self.names = tuple(f"{k}[{sy.legs[i]}]" for k, i in self.coords)
        self.n = len(self.coords)

    # ---- numbers --------------------------------------------------------------------------
    def zeros(self, *shape):
        z = np.zeros((*shape, self.n + 1), dtype=self.dt)
        if self.exact:
            z[...] = Fraction(0)
        return z

    def const(self, v):
        z = self.zeros()
        z[0] = v
        return z

    def cast(self, mask):
        """bool (...) -> 0 / 1 in the number type."""
        return np.where(mask, self.num(1), self.num(0)).astype(self.dt)

    # ---- the state ------------------------------------------------------------------------
    def load(self, key: tuple, s) -> dict:
        """The dual state of the section (key, s): coordinate k has gradient e_k."""
        L = self.L
        prot, win, pin, tact = (np.array(v) for v in key)
        X, TSW = self.zeros(L), self.zeros(L)
        X[self.ref, 0] = self.ipep
        for k, (kind, i) in enumerate(self.coords):
            v = self.num(s[k])
            if kind == "x":
                X[i, 0], X[i, 1 + k] = v, self.num(1)
            elif not prot[i]:
                TSW[i, 0], TSW[i, 1 + k] = -v, self.num(-1)
        TSW[prot, 0] = self.num(_LONG_AGO)
        tact_full = np.zeros((L, L), bool)
        tact_full[self.tmask] = tact.astype(bool)
        return dict(X=X, TSW=TSW, prot=prot.astype(bool), win=win.astype(np.int8),
                    pin=pin.astype(np.int8), tact=tact_full)  # fmt: skip

    def initial(self, x0, prot0) -> dict:
        """A start at t = 0 (``exact_network._Run``: timers as ``model.initial_timer``)."""
        X, TSW = self.zeros(self.L), self.zeros(self.L)
        prot = np.array(prot0, bool)
        for i in range(self.L):
            X[i, 0] = self.num(float(x0[i]))
            TSW[i, 0] = self.num(_LONG_AGO) if prot[i] else -(self.iaep - X[i, 0]) / self.ur
        tact = ~prot[:, None] & (TSW[:, None, 0] + np.where(self.tmask, self.dur, 0) > 0)
        st = dict(X=X, TSW=TSW, prot=prot, win=self.win_of(X[:, 0]), pin=np.zeros(self.L, np.int8),
                  tact=tact & self.tmask)  # fmt: skip
        return st

    def win_of(self, x):
        return np.where(x > self.hi, _ABOVE, np.where(x > self.lo, _INSIDE, _BELOW)).astype(np.int8)

    def key(self, st) -> tuple:
        """Discrete key: flags that matter (window flags of retracting M2 senders only)."""
        ret = ~st["prot"]
        win = np.where(ret & self.m2_send, st["win"], -1)
        tact = st["tact"][self.tmask]
        return (tuple(bool(v) for v in st["prot"]), tuple(int(v) for v in win),
                tuple(int(v) for v in st["pin"]), tuple(bool(v) for v in tact))  # fmt: skip

    def coordinates(self, st, T):
        """(n, 1 + n) dual coordinates of a state at time T."""
        out = self.zeros(self.n)
        for k, (kind, i) in enumerate(self.coords):
            if kind == "x":
                out[k] = st["X"][i]
            elif not st["prot"][i]:
                out[k] = T - st["TSW"][i]
        return out

    # ---- the dynamics (docs/exact-network-spec.md) ----------------------------------------
    def thresholds(self, st):
        """Dual (pep, aep), (L, 1 + n) each."""
        prot, X = st["prot"], st["X"]
        ret = ~prot
        m12 = self.cast(prot) @ self.a1 + self.cast(ret & (st["win"] == _INSIDE)) @ self.a2
        if self.tmask.any():
            m12 = m12 + (self.cast(st["tact"]) * self.a2t).sum(axis=0)
        M3 = self.cast(ret)[:, None] * (self.const(self.iaep)[None] - X) / self.D
        pep = self.a3.T @ M3
        pep[:, 0] = pep[:, 0] + self.ipep + m12
        aep = self.zeros(self.L)
        aep[:, 0] = self.iaep
        if self.has4:
            aep = aep - self.a4.T @ M3
        return pep, aep

    def vel(self, st):
        v = np.where(st["prot"], self.vp, -self.ur).astype(self.dt)
        return np.where(st["pin"] != _FREE, self.num(0), v).astype(self.dt)

    def advance(self, w) -> bool:
        """To the next event instant (snaps, window and timer flags); False if none comes."""
        st = w["st"]
        pep, aep = self.thresholds(st)
        vel = self.vel(st)
        r3 = self.cast(~st["prot"]) * (-vel / self.D)
        dpep = r3 @ self.a3
        daep = -(r3 @ self.a4) if self.has4 else np.zeros(self.L, self.dt) * self.num(0)
        free, prot, X = st["pin"] == _FREE, st["prot"], st["X"]
        closing = np.where(prot, self.vp - daep, self.ur + dpep)
        gap = np.where(prot[:, None], aep - X, X - pep)
        gap = np.where(gap[:, :1] < 0, self.zeros(self.L), gap)  # met already: now
        ok = free & (closing > 0)
        safe = np.where(ok, closing, self.num(1)).astype(self.dt)
        tau = gap / safe[:, None]
        cands = [(tau[i], ("s", i)) for i in np.flatnonzero(ok)]
        moving = self.m2_send & free & ~prot & (st["win"] != _BELOW)
        edge = np.where(st["win"] == _ABOVE, self.hi, self.lo).astype(self.dt)
        for j in np.flatnonzero(moving):
            cands.append(((X[j] - self.const(edge[j])) / self.ur, ("w", j)))
        for j, i in zip(*np.nonzero(st["tact"]), strict=True):
            cands.append((st["TSW"][j] + self.const(self.dur[j, i]) - w["T"], ("t", j, i)))
        if not cands:
            return False
        vals = [c[0][0] for c in cands]
        m = min(range(len(vals)), key=vals.__getitem__)
        tmin = cands[m][0]
        due = [c[1] for c, v in zip(cands, vals, strict=True) if v <= vals[m] + self.tie]
        st["X"] = X + vel[:, None] * tmin[None]
        w["T"] = w["T"] + tmin
        sw = np.zeros(self.L, bool)
        ww = np.zeros(self.L, bool)
        tt = np.zeros((self.L, self.L), bool)
        for d in due:
            if d[0] == "s":
                sw[d[1]] = True
            elif d[0] == "w":
                ww[d[1]] = True
            else:
                tt[d[1], d[2]] = True
        pep, aep = self.thresholds(st)
        snap = np.where(prot[:, None], aep, pep)
        st["X"] = np.where(sw[:, None], snap, st["X"])
        for j in np.flatnonzero(ww):
            st["X"][j] = self.const(edge[j])
        st["win"] = np.where(ww, np.where(st["win"] == _ABOVE, _INSIDE, _BELOW), st["win"]).astype(
            np.int8
        )
        st["tact"] = st["tact"] & ~tt
        hit = (ww[:, None] & (self.a2 != 0)).any(axis=0) | tt.any(axis=0)
        st["pin"][hit & (st["pin"] == _CHAT)] = _FREE
        w["forced"] = sw & ~hit
        w["sig"].append(("e", tuple(sorted(due))))
        return True

    def instant(self, w, first: bool) -> str:
        """Simultaneous rounds at the current time: "section" once the reference has had its
        onset (not at the walk's first instant unless ``first``), "zeno" if it is over budget,
        else "" (docs/exact-network-spec.md, same instant)."""
        st, L, ref, me = w["st"], self.L, self.ref, self.me
        acted = np.zeros(L, np.int64)
        pinned_now = np.zeros(L, bool)
        section = False
        for rnd in range(2 * L + 2):
            pep, aep = self.thresholds(st)
            prot, pin, X = st["prot"], st["pin"], st["X"]
            free = pin == _FREE
            to_ret = prot & free & (X[:, 0] >= aep[:, 0])
            to_pro = ~prot & free & (X[:, 0] <= pep[:, 0])
            if rnd == 0:
                to_ret |= w["forced"] & prot & free
                to_pro |= w["forced"] & ~prot & free
            due = to_ret | to_pro
            if not due.any():
                return "section" if section else ""
            chat = due & ((to_pro & (pep[:, 0] > aep[:, 0])) | (acted > 0))
            if to_pro[ref] and not chat[ref] and (first or w["n_inst"] > 0):
                section = True
                w["budget"][:] = 0
                rel = (pin == _BUDGET) & ~pinned_now
                pin[rel] = _FREE
            over = due & ~chat & (w["budget"] >= me)
            if over[ref]:
                return "zeno"
            normal = due & ~chat & ~over
            pins = chat | over
            st["X"] = np.where(pins[:, None], aep, X)
            for i in np.flatnonzero(due):
                if to_pro[i] or chat[i]:
                    w["onsets"][i].append(w["T"][0])
                w["chatter"] += bool(pins[i])
            w["sig"].append(("r", tuple((int(i), int(to_pro[i]), int(pins[i]))
                                        for i in np.flatnonzero(due))))  # fmt: skip
            sw_ret = (normal & to_ret) | pins
            st["prot"] = ((prot & ~(normal & to_ret)) | (normal & to_pro)) & ~pins
            pin[chat] = _CHAT
            pin[over] = _BUDGET
            for i in np.flatnonzero(sw_ret):
                st["TSW"][i] = w["T"]
            st["win"] = np.where(sw_ret, self.win_of(st["X"][:, 0]), st["win"]).astype(np.int8)
            st["tact"][sw_ret] = self.tmask[sw_ret]
            pinned_now |= pins
            w["budget"] += normal | chat
            acted += due
            rel = self.senders[due].any(axis=0) & (pin == _CHAT) & ~pinned_now
            pin[rel] = _FREE
        raise AssertionError("cascade did not end within 2 L rounds")  # spec: cannot happen

    def walk(self, st, *, first: bool = False, max_instants: int | None = None):
        """Run from the dual state ``st`` (time 0) to the next section. Returns (dual
        coordinates (n, 1 + n), key, dual return time, per-leg onset times, chatter, sig) or
        None if no section comes (no crossing, zeno, instant cap)."""
        cap = max_instants or self.me * self.L * 4
        w = dict(st=st, T=self.zeros(), forced=np.zeros(self.L, bool), sig=[], chatter=0,
                 onsets=[[] for _ in range(self.L)], budget=np.zeros(self.L, np.int64),
                 n_inst=0)  # fmt: skip
        if first:
            r = self.instant(w, True)
            if r == "zeno":
                return None
            if r == "section":
                return self._close(w)
        while w["n_inst"] < cap:
            if not self.advance(w):
                return None
            w["n_inst"] += 1
            r = self.instant(w, first)
            if r == "zeno":
                return None
            if r == "section":
                return self._close(w)
        return None

    def _close(self, w):
        st, T = w["st"], w["T"]
        coords = self.coordinates(st, T)
        # the next walk starts at time 0: switch times relative to the section
        st["TSW"] = np.where(st["prot"][:, None], st["TSW"], st["TSW"] - T[None])
        return coords, self.key(st), T, w["onsets"], w["chatter"], tuple(w["sig"])

    def step(self, key, s) -> Return | None:
        """One return of the map from the section (key, s), as floats."""
        out = self.walk(self.load(key, s))
        if out is None:
            return None
        coords, key1, T, onsets, chatter, sig = out
        A = np.array(coords[:, 1:], float)
        s = np.asarray([float(v) for v in s])
        s1 = np.array(coords[:, 0], float)
        return Return(key, key1, s, s1, A, s1 - A @ s, float(T[0]),
                      tuple(tuple(float(t) for t in o) for o in onsets), chatter, sig)  # fmt: skip

    def first(self, x0, prot0):
        """(key, s) of the first section reached from a start at t = 0, or None."""
        out = self.walk(self.initial(x0, prot0), first=True)
        if out is None:
            return None
        return out[1], np.array(out[0][:, 0], float)

    def exact_step(self, key, s):
        """One return in this walk's numbers (Fraction when ``exact``): (A (n, n), b (n,),
        image (n,), key_out, sig) as object arrays, or None."""
        out = self.walk(self.load(key, s))
        if out is None:
            return None
        coords, key1, _, _, _, sig = out
        A = coords[:, 1:]
        return A, coords[:, 0] - A @ np.array([self.num(v) for v in s], dtype=self.dt), \
            coords[:, 0], key1, sig  # fmt: skip


# ---- fixed sets from many starts -------------------------------------------------------------


def _compose(rets) -> tuple[np.ndarray, np.ndarray]:
    """(A, b) of the p returns ``rets`` applied in order."""
    n = len(rets[0].s)
    A, b = np.eye(n), np.zeros(n)
    for r in rets:
        A, b = r.A @ A, r.A @ b + r.b
    return A, b


def _solve(A, b) -> np.ndarray | None:
    """The solution of (I - A) s = b, None when I - A is (numerically) singular."""
    M = np.eye(len(b)) - A
    if len(b) == 0 or np.linalg.cond(M) > 1e10:
        return None
    return np.linalg.solve(M, b)


def _chain(walk: _Walk, key, s, p: int) -> list[Return] | None:
    out = []
    for _ in range(p):
        r = walk.step(key, s)
        if r is None:
            return None
        out.append(r)
        key, s = r.key_out, r.s1
    return out


def _close(a, b) -> bool:
    return bool(np.max(np.abs(a - b), initial=0.0) <= SAME * (1 + np.max(np.abs(b), initial=0.0)))


def _verify(walk: _Walk, template: list[Return], s) -> list[Return] | None:
    """The p returns from s if they take the template's event sequences and come back to s
    (s is a fixed point of the template's piece and lies in it), else None."""
    rets = _chain(walk, template[0].key_in, s, len(template))
    if rets is None or rets[-1].key_out != template[0].key_in:
        return None
    if any(r.sig != t.sig for r, t in zip(rets, template, strict=True)):
        return None
    return rets if _close(rets[-1].s1, s) else None


def _converge(walk: _Walk, key, s, n_max: int, pieces: dict) -> list[Return] | None:
    """Iterate the map from (key, s) until it reaches a fixed point or a p-cycle
    (p <= MAX_PERIOD):
    the orbit's returns, or None (no section, or no convergence in ``n_max`` returns).
    Every piece met is recorded in ``pieces`` ((key, sig) -> one Return on it)."""
    hist: list[Return] = []
    tried: dict = {}
    for _ in range(n_max):
        r = walk.step(key, s)
        if r is None:
            return None
        hist.append(r)
        pieces.setdefault((r.key_in, r.sig), r)
        for p in range(1, min(MAX_PERIOD, len(hist)) + 1):
            if r.key_out == hist[-p].key_in and _close(r.s1, hist[-p].s):
                return _verify(walk, hist[-p:], hist[-p].s) or hist[-p:]
            if (
                len(hist) >= 2 * p
                and r.key_out == hist[-p].key_in
                and all(hist[-i].sig == hist[-i - p].sig for i in range(1, p + 1))
            ):
                got = _shortcut(walk, hist, p, tried)
                if got is not None:
                    return got
        key, s = r.key_out, r.s1
    return None


def _shortcut(walk: _Walk, hist: list[Return], p: int, tried: dict) -> list[Return] | None:
    """The orbit of the last p pieces' fixed point sx if the iteration goes there: sx in the
    pieces (``_verify``), or, once the cycle of pieces has repeated 3 times and the iterate is
    within 1e-2 of sx, sx on the pieces' closure (an edge, a tie: the point 1e-6 from sx
    towards the iterate takes the same pieces; they are convex, being cut out by linear
    inequalities in s, so the segment to sx lies in them) — then the orbit from that point.
    Each cycle of pieces is solved once (``tried``: cycle -> sx, None or "edge" if refuted)."""
    cyc = (hist[-p].key_in, tuple(h.sig for h in hist[-p:]))
    if cyc not in tried:
        A, b = _compose(hist[-p:])
        # iteration converges to contracting pieces' points only
        contracting = np.max(np.abs(np.linalg.eigvals(A)), initial=0.0) < 1
        sx = _solve(A, b) if contracting else None
        tried[cyc] = sx
        got = None if sx is None else _verify(walk, hist[-p:], sx)
        if got is not None:
            return got
    sx = tried[cyc]
    if not isinstance(sx, np.ndarray) or len(hist) < 3 * p:
        return None
    if any(hist[-i].sig != hist[-i - 2 * p].sig for i in range(1, p + 1)):
        return None
    d = hist[-p].s - sx  # hist[-p].s starts the cycle: it lies in its pieces
    dist = float(np.max(np.abs(d), initial=0.0))
    if not 0 < dist < 1e-2:
        return None
    # 1e-6 from sx, not closer: on a tie two events within tie_tol of each other merge into
    # one instant already ~1e-8 from sx (a different event sequence by construction)
    got = _verify(walk, hist[-p:], sx + d * (min(1e-6, dist / 2) / dist))
    if got is None:
        tried[cyc] = "edge"  # sx is not on the closure: do not try again
    return got


def _limit(orbit: list[Return]) -> np.ndarray:
    """The orbit's point: the fixed point of its pieces when that lies within 1e-5 of the
    iterate (an iteration converging onto a piece's edge stops SAME short of it), else the
    iterate."""
    s0 = orbit[0].s
    sx = _solve(*_compose(orbit))
    return sx if sx is not None and np.max(np.abs(sx - s0), initial=0.0) < 1e-5 else s0


def _sides(walk: _Walk, orbit: list[Return], s0, lam, vecs) -> tuple:
    """Per real eigenvector v of A: the multipliers v . A_side v of the pieces on either side
    of the fixed point s0 along v (None where the map jumps there)."""
    key, p = orbit[0].key_in, len(orbit)
    out = []
    for k in range(len(lam)):
        if abs(lam[k].imag) > 1e-12:
            continue
        v = np.real(vecs[:, k])
        v = v / np.linalg.norm(v)
        side = []
        for sg in (-1.0, 1.0):
            rets = _chain(walk, key, s0 + sg * EPS_SIDE * v, p)
            if rets is None or rets[-1].key_out != key:
                side.append(None)
                continue
            As, bs = _compose(rets)
            jump = not _close(As @ s0 + bs, s0)
            side.append(None if jump else float(v @ As @ v))
        out.append(tuple(side))
    return tuple(out)


def _classify(lam, sides) -> str:
    """Interior class from the moduli; along each real eigenvector ``returnmap.classify`` of
    the one-sided multipliers; the worst class wins (unstable > half-stable > neutral)."""
    found = []
    for left, right in sides:
        both = [v for v in (left, right) if v is not None]
        if both:
            found.append(classify(*(both * 2)[:2]))
    for v in lam:
        if abs(v.imag) > 1e-12:
            m = abs(v)
            found.append("stable" if m < 1 - 1e-9 else "unstable" if m > 1 + 1e-9 else "neutral")
    if not found:
        return "stable"
    return max(found, key=CLASSES.index)


def _state(walk: _Walk, orbit: list[Return], count: int, n_starts: int, legs) -> State:
    A, _ = _compose(orbit)
    lam, vecs = np.linalg.eig(A) if len(A) else (np.zeros(0, complex), np.zeros((0, 0)))
    order = np.argsort(-np.abs(lam), kind="stable")
    lam, vecs = lam[order], vecs[:, order]
    s0 = _limit(orbit)
    sides = _sides(walk, orbit, s0, lam, vecs)
    at = _chain(walk, orbit[0].key_in, s0, len(orbit)) if s0 is not orbit[0].s else None
    if at is not None and at[-1].key_out == orbit[0].key_in:
        orbit = at  # phases and times at the limit (continuous across an edge or a tie)
    T = sum(r.period for r in orbit)
    phased = [i for i in range(walk.L) if i != walk.ref]
    multi = sorted({legs[i] for r in orbit for i in phased if len(r.onsets[i]) > 1})
    cs, sn, ok = np.zeros(len(phased)), np.zeros(len(phased)), np.ones(len(phased), bool)
    for r in orbit:
        for p, i in enumerate(phased):
            if len(r.onsets[i]) != 1 or r.chatter:
                ok[p] = False
                continue
            phi = math.fmod(r.onsets[i][0] / r.period, 1.0)
            cs[p] += math.cos(2 * math.pi * phi)
            sn[p] += math.sin(2 * math.pi * phi)
    ph = np.where(ok, np.mod(np.arctan2(sn, cs) / (2 * math.pi), 1.0), np.nan)
    ph = np.where(np.abs(ph - 1.0) < 1e-12, 0.0, ph)
    return State(
        classification=_classify(lam, sides), period=len(orbit), multipliers=lam, sides=sides,
        basin=count / max(n_starts, 1), phases=ph, phased=tuple(legs[i] for i in phased),
        multi=tuple(multi), s=s0.copy(), coords=walk.names, prot=orbit[0].key_in[0],
        period_time=T, continuum=bool(np.any(np.abs(np.abs(lam) - 1) <= 1e-9)),
        key=orbit[0].key_in,
    )  # fmt: skip


def _match(groups: list[dict], orbit: list[Return]) -> dict | None:
    """The group of an orbit already found: same period and an orbit point within SAME of
    this one's, or (neutral continua) a shared piece."""
    for g in groups:
        other = g["orbit"]
        if len(other) != len(orbit):
            continue
        if any(o.key_in == orbit[0].key_in and _close(o.s, orbit[0].s) for o in other):
            return g
        if g["continuum"] and {o.sig for o in other} & {o.sig for o in orbit}:
            return g
    return None


def draw_starts(L: int, n: int, seed: int, ipep: float = -1.0, iaep: float = 1.0):
    """The Fig. 2 protocol's initial states (as ``Network.initial_states``): start i from its
    own stream ``default_rng([seed, i])``, each leg uniform in [IPEP, IAEP] x {v_p, v_r}.
    Returns x0 (n, L) float, prot0 (n, L) bool."""
    x0, prot0 = np.empty((n, L)), np.empty((n, L), bool)
    for i in range(n):
        rng = np.random.default_rng([seed, i])
        x0[i] = rng.uniform(ipep, iaep, L)
        prot0[i] = rng.integers(0, 2, L).astype(bool)
    return x0, prot0


class Analysis(NamedTuple):
    """``states`` with its bookkeeping: starts run, starts that did not converge within
    ``n_max`` returns (or never reached a section), pieces solved for unstable states."""

    states: list[State]
    starts: int
    unresolved: int
    pieces: int


def analyse(sy: System, *, starts=50, seed: int = 0, n_max: int = 400,
            max_pieces: int = 2000) -> Analysis:  # fmt: skip
    """Every phase state of the network ``sy`` reached from ``starts`` random starts (an int:
    ``draw_starts``; or a pair (x0, prot0) of (N, L) arrays) plus the fixed points of every
    piece they visited (``(I - A) s = b`` solved and checked to lie in its piece): the
    unstable ones, which iteration never reaches. States are ordered by basin, largest first."""
    walk = _Walk(sy)
    if isinstance(starts, int | np.integer):
        x0, prot0 = draw_starts(walk.L, int(starts), seed, sy.ipep, sy.iaep)
    else:
        x0, prot0 = (np.asarray(v) for v in starts)
    groups: list[dict] = []
    pieces: dict = {}
    unresolved = 0
    for n in range(len(x0)):
        sec = walk.first(x0[n], prot0[n])
        orbit = None if sec is None else _converge(walk, *sec, n_max, pieces)
        if orbit is None:
            unresolved += 1
            continue
        g = _match(groups, orbit)
        if g is None:
            lam = np.linalg.eigvals(_compose(orbit)[0]) if len(orbit[0].s) else np.zeros(0)
            g = dict(orbit=orbit, count=0, continuum=bool(np.any(np.abs(np.abs(lam) - 1) <= 1e-9)))
            groups.append(g)
        g["count"] += 1
    solved = 0
    for (key, _), r in list(pieces.items())[:max_pieces]:
        if r.key_out != key:
            continue
        solved += 1
        sx = _solve(r.A, r.b)
        got = None if sx is None else _verify(walk, [r], sx)
        if got is not None and _match(groups, got) is None:
            groups.append(dict(orbit=got, count=0, continuum=False))
    out = _merge([_state(walk, g["orbit"], g["count"], len(x0), sy.legs) for g in groups])
    out.sort(key=lambda st: (-st.basin, CLASSES.index(st.classification)))
    return Analysis(out, len(x0), unresolved, solved)


def _merge(found: list[State]) -> list[State]:
    """One state per phase state: orbits of one class whose phases agree to 1e-6 on every leg
    (NaN with NaN) are one periodic motion seen through different section keys (a leg
    switching at the reference's very instant lands on either side of the tie: the in-phase
    states, and vbar = 1 where a half cycle is exactly D / v_p); their basins add up, the
    representative is the one with the larger basin (ties: the shorter period). Points of a
    neutral continuum are never merged this way (their phases differ)."""
    out: list[State] = []
    for st in sorted(found, key=lambda s: (-s.basin, s.period)):
        for k, o in enumerate(out):
            d = np.abs(np.mod(st.phases - o.phases + 0.5, 1.0) - 0.5)
            same_nan = np.array_equal(np.isnan(st.phases), np.isnan(o.phases))
            if (
                o.classification == st.classification
                and same_nan
                and np.all(np.nan_to_num(d) <= 1e-6)
            ):
                out[k] = o._replace(basin=o.basin + st.basin)
                break
        else:
            out.append(st)
    return out


def states(cfg, vbar: float, *, starts=50, seed: int | None = None, scale: float | None = None,
           n_max: int = 400) -> list[State]:  # fmt: skip
    """The phase states of config ``cfg``'s network at speed ``vbar`` (``analyse``): a list of
    ``State``, largest basin first. seed: default the config's ``sweep.ic.seed`` (0 for a
    pair). scale: the ``sweep.alpha`` value (default the config's first)."""
    seed = (cfg.network.seed if cfg.network is not None else 0) if seed is None else seed
    return analyse(system(cfg, vbar, scale), starts=starts, seed=seed, n_max=n_max).states


def exact_fixed_point(sy: System, st: State):
    """The fixed point of ``st``'s piece in rational arithmetic (period 1): A, b from the walk
    in Fractions at ``st.s``, ``(I - A) s = b`` solved exactly, the map applied exactly there.
    Returns (s (n,) Fractions, image (n,) Fractions, same_piece: bool)."""
    w, key = _Walk(sy, exact=True), st.key
    A, b, _, _, sig = w.exact_step(key, st.s)
    s = _rational_solve(np.eye(len(b), dtype=object) * Fraction(1) - A, b)
    A1, b1, img, key1, sig1 = w.exact_step(key, s)
    return s, img, bool(sig1 == sig and key1 == key)


def _rational_solve(M, b) -> np.ndarray:
    """Gaussian elimination in Fractions (M (n, n), b (n,) object arrays)."""
    n = len(b)
    M = [list(row) + [b[i]] for i, row in enumerate(M)]
    for c in range(n):
        piv = next(r for r in range(c, n) if M[r][c] != 0)
        M[c], M[piv] = M[piv], M[c]
        for r in range(n):
            if r != c and M[r][c] != 0:
                f = M[r][c] / M[c][c]
                M[r] = [x - f * y for x, y in zip(M[r], M[c], strict=True)]
    return np.array([M[i][n] / M[i][i] for i in range(n)], dtype=object)


# ---- sweeps ----------------------------------------------------------------------------------


def sweep(cfg, vbar=None, scales=None, *, starts=50, seed: int | None = None, n_max: int = 400,
          progress=None):  # fmt: skip
    """``analyse`` over speeds ``vbar`` (default the config's grid) and ``scales`` (the
    ``sweep.alpha`` values, default the config's) into an ``xarray.Dataset``.

    Dims ``(alpha, vbar)``: ``n_stable``, ``n_half_stable``, ``n_neutral``, ``n_unstable``,
    ``n_attracting`` (stable + half-stable + neutral with a basin), ``unresolved`` (fraction of
    starts). Dims ``(alpha, vbar, state)``, padded (class "", NaN): ``classification``,
    ``basin``, ``period``, ``period_time``, ``rho`` (largest multiplier modulus), ``phase``
    (with ``leg``: the phased legs). ``progress(done, total)`` is called after each slice.
    """
    import xarray as xr

    vbar = np.atleast_1d(np.asarray(cfg.vbar if vbar is None else vbar, float))
    scales = np.atleast_1d(np.asarray(cfg.alpha if scales is None else scales, float))
    seed = (cfg.network.seed if cfg.network is not None else 0) if seed is None else seed
    res = {}
    for a, sc in enumerate(scales):
        for v, vb in enumerate(vbar):
            res[a, v] = analyse(system(cfg, vb, sc), starts=starts, seed=seed, n_max=n_max)
            if progress is not None:
                progress(len(res), len(scales) * len(vbar))
    first = next(iter(res.values()))
    legs = system(cfg, vbar[0], scales[0]).legs
    ref = system(cfg, vbar[0], scales[0]).ref
    phased = [leg for i, leg in enumerate(legs) if i != ref]
    S = max(1, max(len(r.states) for r in res.values()))
    shape = (len(scales), len(vbar))
    cls = np.full((*shape, S), "", dtype="<U11")
    basin, per_t, rho = (np.full((*shape, S), np.nan) for _ in range(3))
    period = np.zeros((*shape, S), np.int32)
    phase = np.full((*shape, S, len(phased)), np.nan)
    counts = {c: np.zeros(shape, np.int32) for c in CLASSES}
    attracting, unres = np.zeros(shape, np.int32), np.zeros(shape)
    for (a, v), r in res.items():
        unres[a, v] = r.unresolved / max(r.starts, 1)
        for k, st in enumerate(r.states):
            cls[a, v, k], basin[a, v, k], period[a, v, k] = st.classification, st.basin, st.period
            per_t[a, v, k] = st.period_time
            rho[a, v, k] = float(np.max(np.abs(st.multipliers), initial=0.0))
            phase[a, v, k] = st.phases
            counts[st.classification][a, v] += 1
            attracting[a, v] += st.classification in ATTRACTING and st.basin > 0
    dims, sdims = ("alpha", "vbar"), ("alpha", "vbar", "state")
    data = {f"n_{c.replace('-', '_')}": (dims, counts[c]) for c in CLASSES}
    data.update(
        n_attracting=(dims, attracting), unresolved=(dims, unres),
        classification=(sdims, cls), basin=(sdims, basin), period=(sdims, period),
        period_time=(sdims, per_t), rho=(sdims, rho), phase=((*sdims, "leg"), phase),
    )  # fmt: skip
    ds = xr.Dataset(
        data,
        coords={"alpha": scales, "vbar": vbar, "state": np.arange(S), "leg": phased},
        attrs={"legjax_kind": "netmap-states", "reference": legs[ref], "starts": first.starts,
               "seed": int(seed), "n_max": int(n_max),
               "coords": ", ".join(_Walk(system(cfg, vbar[0], scales[0])).names)},
    )  # fmt: skip
    ds["basin"].attrs["long_name"] = "fraction of the starts that reach the state"
    ds["phase"].attrs["long_name"] = "relative phase against the reference (cycle's own length)"
    ds["rho"].attrs["long_name"] = "largest modulus of the return map's multipliers"
    return ds
