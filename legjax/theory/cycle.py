"""One cycle of the sender, propagated exactly and symbolically (``docs/exact-spec.md``).

Between events every position is linear in time, so when the receiver L2 starts at an unknown
position ``x0``, every later position and event time is an affine form ``a + b * x0``. Each
branch the dynamics take (does L2 reach the IAEP before the segment ends? does it meet the
PEP?) compares two affine forms; deciding it at one probe point ``x0 = x*`` and recording the
root of the difference yields the whole interval of ``x0`` that takes the same branches. That
interval is one piece of a return map, found exactly: its ends are roots of linear equations
(the preimages of segment endpoints of sect. 3), never points read off a grid.

Arithmetic is generic: pass ``fractions.Fraction`` parameters and every breakpoint, slope,
intercept and event time comes out as an exact rational (used to check the paper's closed
forms, see ``docs/theory.md``); pass floats for speed.

Pure Python on purpose: this is the theory side and the independent oracle of the vectorised
JAX engine (``legjax.engine.exact``), which implements the same spec without sharing code with it.
"""

from __future__ import annotations

import dataclasses
from fractions import Fraction
from typing import NamedTuple

Num = float | Fraction


class Aff(NamedTuple):
    """The affine form ``a + b * x0`` in the unknown initial position ``x0``."""

    a: Num
    b: Num

    def __add__(self, o):  # type: ignore[override]
        return Aff(self.a + o.a, self.b + o.b) if isinstance(o, Aff) else Aff(self.a + o, self.b)

    def __sub__(self, o):
        return Aff(self.a - o.a, self.b - o.b) if isinstance(o, Aff) else Aff(self.a - o, self.b)

    def scale(self, k: Num) -> Aff:
        return Aff(self.a * k, self.b * k)

    def div(self, k: Num) -> Aff:
        return Aff(self.a / k, self.b / k)

    def at(self, x: Num) -> Num:
        return self.a + self.b * x


def const(v: Num) -> Aff:
    return Aff(v, v * 0)


@dataclasses.dataclass(frozen=True)
class Segment:
    """One right-open time segment ``[ts, te)`` of PEP_2 over a cycle: ``p0 + slope (s - ts)``.

    line: label of the PEP piece this segment lies on ("s1", "s2", ...); jump: label of the
    vertical piece at ``ts`` when the PEP jumps there (None when it is continuous).
    """

    ts: Num
    te: Num
    p0: Num
    slope: Num
    line: str
    jump: str | None


@dataclasses.dataclass(frozen=True)
class Geometry:
    """The pair of sect. 2: L1 drives L2 through couplings ``a = (a1, a2, a3)`` (eq. 5).

    vbar: normalized speed -v_r / v_p (> 0). a: strengths of M1, M2, M3 from L1 to L2.
    iaep, ipep, c, vp: model constants (paper: 1, -1, 0.1, 1). Any numeric type that supports
    + - * / and comparisons (float, Fraction).
    """

    vbar: Num
    a: tuple[Num, Num, Num]
    iaep: Num = 1.0
    ipep: Num = -1.0
    c: Num = 0.1
    vp: Num = 1.0

    @property
    def D(self) -> Num:  # noqa: N802  (the paper's name)
        return abs(self.iaep - self.ipep)

    @property
    def ur(self) -> Num:
        """Retraction speed |v_r| = vbar * v_p."""
        return self.vbar * self.vp

    @property
    def Tp(self) -> Num:  # noqa: N802
        """Protraction duration D / v_p of L1 (start of its retraction, eq. 6)."""
        return self.D / self.vp

    @property
    def T1(self) -> Num:  # noqa: N802
        """Period D / v_p + D / |v_r| of L1."""
        return self.D / self.vp + self.D / self.ur

    def segments(self) -> tuple[Segment, ...]:
        """PEP_2 over one cycle (eqs. 7, 12, 13 combined; ``docs/exact-spec.md``).

        Labels follow the PEP curve on [0, T1) in time order, a vertical jump counting as a
        piece of its own, so M1 has s1 (IPEP + a1), s2 (its trailing edge), s3 (IPEP) as in
        sect. 3, and M2 has five pieces as in sect. 4. The drop at T1 back to the start value
        is not labelled (sect. 5 counts it as M3's third segment).
        """
        a1, a2, a3 = self.a
        k = a3 * self.ur / self.D
        tw = self.Tp + self.c * self.iaep / self.ur
        raw = [
            (self.Tp * 0, self.Tp, self.ipep + a1, k * 0),
            (self.Tp, tw, self.ipep + a2, k),
            (tw, self.T1, self.ipep + a3 * (tw - self.Tp) * self.ur / self.D, k),
        ]
        out: list[Segment] = []
        n = 0
        for ts, te, p0, slope in raw:
            if not te > ts:
                continue
            if not out:
                n += 1
                out.append(Segment(ts, te, p0, slope, f"s{n}", None))
                continue
            prev = out[-1]
            end = prev.p0 + prev.slope * (prev.te - prev.ts)
            jump = None
            if p0 != end:
                n += 1
                jump = f"s{n}"
            if jump is None and slope == prev.slope:
                out.append(Segment(ts, te, p0, slope, prev.line, None))
                continue
            n += 1
            out.append(Segment(ts, te, p0, slope, f"s{n}", jump))
        return tuple(out)


class Oracle:
    """Decides comparisons of affine forms at ``x0 = x* + 0`` and keeps the interval of ``x0``
    on which every decision made so far stays the same.

    Ties at ``x*`` itself are broken by the sign of the slope (the right limit), so a probe at
    a breakpoint sees the piece to its right. For floats, values within ``tol`` relative of
    zero count as ties (a breakpoint computed by one root may be off by an ulp in another).
    """

    def __init__(self, x: Num, lo: Num, hi: Num, tol: float):
        self.x, self.lo, self.hi, self.tol = x, lo, hi, tol

    def sign(self, h: Aff) -> int:
        v = h.a + h.b * self.x
        if h.b != 0:
            r = -h.a / h.b
            if r <= self.x:
                self.lo = max(self.lo, r)
            elif r - self.x > self.tol * (1 + abs(self.x)):  # an ulp above x* is x* itself
                self.hi = min(self.hi, r)
        scale = abs(h.a) + abs(h.b * self.x)
        if v != 0 and abs(v) > self.tol * scale:
            return 1 if v > 0 else -1
        return (h.b > 0) - (h.b < 0)

    def lt(self, f: Aff, g: Aff) -> bool:
        return self.sign(f - g) < 0

    def le(self, f: Aff, g: Aff) -> bool:
        return self.sign(f - g) <= 0


class Onset(NamedTuple):
    """A protraction onset of L2: local time in the cycle (affine in x0), PEP piece label,
    and whether it happened with the PEP above the AEP (chatter)."""

    t: Aff
    label: str
    chatter: bool


class CycleOut(NamedTuple):
    """State at T1, onsets, labels of the pieces hit, and the path: (local time, position)
    at the cycle start, every event and every segment end (L2 is linear in between)."""

    x: Aff
    prot: bool
    onsets: tuple[Onset, ...]
    labels: tuple[str, ...]
    path: tuple[tuple[Aff, Aff], ...]


def one_cycle(g: Geometry, segs, x: Aff, prot: bool, orc: Oracle, max_events: int) -> CycleOut:
    """Propagate L2 from local time 0 to T1 of one sender cycle (``docs/exact-spec.md``).

    x: L2's position at the sender's onset, affine in x0; prot: its color (True = v_p).
    Returns the state at T1, the onsets and the sequence of pieces hit ("s0" is the IAEP).
    """
    iaep, vp, ur = g.iaep, g.vp, g.ur
    onsets: list[Onset] = []
    labels: list[str] = []
    t = const(segs[0].ts)
    events = 0
    si, at_start = 0, True
    path = [(t, x)]
    while si < len(segs):
        if path[-1][0] is not t:
            path.append((t, x))
        sg = segs[si]
        te = const(sg.te)

        def pin(te=te):
            nonlocal x, prot, t, si, at_start
            x, prot, t, si, at_start = const(iaep), False, te, si + 1, True

        if events >= max_events:
            labels.append("chatter")
            pin()
            continue
        if prot:
            t_hit = t + (const(iaep) - x).div(vp)
            if orc.lt(t_hit, te):
                t, x, prot, at_start = t_hit, const(iaep), False, False
                labels.append("s0")
                events += 1
                continue
            x = x + (te - t).scale(vp)
            t, si, at_start = te, si + 1, True
            continue
        p = const(sg.p0) + (t - sg.ts).scale(sg.slope)
        if orc.le(x, p):
            label = sg.jump if (at_start and sg.jump) else sg.line
        else:
            rate = ur + sg.slope
            t_hit = t + (x - p).div(rate) if rate > 0 else None
            if t_hit is None or not orc.lt(t_hit, te):
                x = x - (te - t).scale(ur)
                t, si, at_start = te, si + 1, True
                continue
            x = x - (t_hit - t).scale(ur)
            t = t_hit
            p = const(sg.p0) + (t - sg.ts).scale(sg.slope)
            label = sg.line
        events += 1
        chat = orc.lt(const(iaep), p)
        onsets.append(Onset(t, label, chat))
        labels.append(label)
        prot, at_start = True, False
        if chat:
            pin()
    path.append((t, x))
    return CycleOut(x, prot, tuple(onsets), tuple(labels), tuple(path))
