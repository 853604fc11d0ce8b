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
import math
from collections.abc import Callable
from fractions import Fraction
from typing import NamedTuple

_U = 2.0**-53  # unit roundoff of float64 (round to nearest)
_SAFETY = 4.0  # a comparison is decided only when the gap exceeds this many error bounds
_TINY = 2.0**-1022  # the smallest normal float64
_SUBNORMAL = 2.0**-1074  # the smallest subnormal (math.ulp(0.0))


class Undecided(ArithmeticError):
    """A guarded comparison whose two sides lie within their rounding-error bounds: only the
    exact computation (``Fraction`` of the same float inputs) can decide it."""


class TooCostly(Undecided):
    """A guarded walk whose exact decisions cost more than ``EXACT_BUDGET`` (bits summed): the
    float errors there are as large as the quantities decided (e.g. 1 - vbar one ulp from 0,
    every cycle too close to call) and the exact recomputation grows with every cycle."""


# Exact work one guarded walk may do, as the sum over its exact decisions of the size (bits of
# the denominator) of the form decided: a guard on cost, not a proof of it. Paper points need
# at most ~1.1e7 (M3 at (0.5, 0.1), retraction: 650 decisions of up to 17,521 bits, 1.5 s);
# M3 at vbar = 1 - 2**-53, where every cycle needs an exact decision of ~25,000 bits, passes
# 1e8 (this budget) in about 18 s and would then run for many minutes (the Fraction walk as long).
EXACT_BUDGET = 100_000_000


def _bits(q) -> int:
    """Bits of the denominator of an exact number (0 for a float or an int)."""
    return q.denominator.bit_length() if isinstance(q, Fraction) else 0


class Fl:
    """A float64 value ``v`` with a bound ``e`` on its distance to the exact value of the same
    computation done in rationals from the same (dyadic) float inputs.

    Arithmetic propagates the bound (first-order running error analysis, each rounding adding
    ``u |result|``); comparisons decide only when the gap exceeds ``_SAFETY`` times the summed
    bounds (the slack absorbs second-order terms and the rounding of the bounds themselves),
    return the exact answer when both bounds are 0, and raise ``Undecided`` otherwise. So every
    branch a computation in ``Fl`` takes is the branch the exact computation takes.
    """

    __slots__ = ("v", "e")

    def __init__(self, v: float, e: float = 0.0):
        self.v, self.e = v, e

    def __add__(self, o):
        if type(o) is Fl:
            if self.e == 0.0 and o.e == 0.0:
                return _two_sum(self.v, o.v)
            z = self.v + o.v
            return Fl(z, self.e + o.e + _U * abs(z))
        z = self.v + o
        return Fl(z, self.e + _U * abs(z))

    __radd__ = __add__

    def __sub__(self, o):
        if type(o) is Fl:
            if self.e == 0.0 and o.e == 0.0:
                return _two_sum(self.v, -o.v)
            z = self.v - o.v
            return Fl(z, self.e + o.e + _U * abs(z))
        z = self.v - o
        return Fl(z, self.e + _U * abs(z))

    def __rsub__(self, o):
        z = o - self.v
        return Fl(z, self.e + _U * abs(z))

    def __neg__(self):
        return Fl(-self.v, self.e)

    def __abs__(self):
        return Fl(abs(self.v), self.e)

    def __mul__(self, o):
        if type(o) is Fl:
            z = self.v * o.v
            e = abs(self.v) * o.e + abs(o.v) * self.e + self.e * o.e + _U * abs(z)
            return Fl(z, e)
        z = self.v * o
        return Fl(z, abs(o) * self.e + _U * abs(z))

    __rmul__ = __mul__

    def __truediv__(self, o):
        o = o if type(o) is Fl else Fl(float(o))
        if not abs(o.v) > _SAFETY * o.e:
            raise Undecided("division by a value within its error bound of 0")
        z = self.v / o.v
        return Fl(z, (self.e + abs(z) * o.e) / (abs(o.v) - o.e) + _U * abs(z))

    def __rtruediv__(self, o):
        return Fl(float(o)) / self

    def _sign(self, o) -> int:
        """Exact sign of (self - o)."""
        if type(o) is Fl:
            d, e = self.v - o.v, self.e + o.e
        else:
            d, e = self.v - o, self.e  # fl(v - o) has the sign of v - o
        if e == 0.0 or abs(d) > _SAFETY * e:
            return (d > 0) - (d < 0)
        raise Undecided(self, o)  # (no message formatting: this path is taken often)

    def __lt__(self, o):
        return self._sign(o) < 0

    def __le__(self, o):
        return self._sign(o) <= 0

    def __gt__(self, o):
        return self._sign(o) > 0

    def __ge__(self, o):
        return self._sign(o) >= 0

    def __eq__(self, o):
        if not isinstance(o, Fl | int | float):
            return NotImplemented
        return self._sign(o) == 0

    def __ne__(self, o):
        if not isinstance(o, Fl | int | float):
            return NotImplemented
        return self._sign(o) != 0

    def __hash__(self):
        return hash((self.v, self.e))

    def __float__(self):
        return self.v

    def __repr__(self):
        return f"Fl({self.v!r}, {self.e:.3g})"


def _two_sum(a: float, b: float) -> Fl:
    """a + b of two exact values with its exact rounding error (Knuth's TwoSum), so sums of
    inputs that floats represent exactly (IPEP + alpha1, ...) keep a bound of 0."""
    z = a + b
    bb = z - a
    return Fl(z, abs((a - (z - bb)) + (b - bb)))


def _root(form) -> Fraction:
    """Exact root of a recorded form (ordinal, a, b, thunk of the exact form in x0); the
    initial bound's form is the constant (hi, 0), read as its value."""
    he = form[3]()
    if form[1] is None:
        return Fraction(he.a.v)
    return -he.a / he.b


def _fl(q: Fraction) -> Fl:
    """An exact rational as a guarded float (bound: its rounding, 0 when it is a float).

    On integers: float(q) and float(|Fraction(v) - q|) are the correctly rounded quotients
    n / d and |a d - n b| / (b d) (v = a / b), which Python's int division gives as they
    are, without the reductions of ``Fraction``'s arithmetic.

    Beyond the float range (|q| > the largest float: the root of a nearly flat form, M3 at
    alpha3 = 2.5) it is the infinity of its sign with bound 0, which compares with every
    finite float as q does (Python's division raises there instead of rounding).

    Below the normal range the quotients round to multiples of the smallest subnormal,
    absolute errors up to half of one that no relative factor covers (q = 2**-1080 rounded
    to 0.0 with bound 0.0: an exact zero): an inexact rounding whose bound is subnormal gets
    one smallest subnormal added."""
    if type(q) is float:
        return Fl(q, 0.0)
    n, d = q.numerator, q.denominator
    try:
        v = n / d
    except OverflowError:
        return Fl(math.inf if n > 0 else -math.inf, 0.0)
    a, b = v.as_integer_ratio()
    err = abs(a * d - n * b)
    e = err / (b * d) * (1 + 4 * _U)
    if e < _TINY and err:
        e += _SUBNORMAL
    return Fl(v, e)


def _sign_at(h, x: Fraction) -> int:
    """The sign of h.a + h.b * x for rationals (or ints), on integers: with h.a = p/q,
    h.b = r/s and x = u/w (denominators > 0) it is the sign of p s w + r u q. The value
    itself is never reduced (its gcds, on the large numbers of long chains, were most of an
    exact decision's cost)."""
    a, b = h
    v = a.numerator * b.denominator * x.denominator + b.numerator * x.numerator * a.denominator
    return (v > 0) - (v < 0)


def fmax(x: Fl, y: Fl) -> Fl:
    """An enclosure of max(x, y) that decides nothing: the one that is the larger whatever
    the exact values (its interval lies above the other's), else the max of the values with
    the max of the bounds. The first case keeps the bound of a piece's end from growing with
    every far-away root of a nearly flat form (M3's contracting iterates: a root with a huge
    bound far below the probe made every later zero test Undecided)."""
    if x.v - x.e >= y.v + y.e:
        return x
    if y.v - y.e >= x.v + x.e:
        return y
    return Fl(max(x.v, y.v), max(x.e, y.e))


def fmin(x: Fl, y: Fl) -> Fl:
    """An enclosure of min(x, y), as ``fmax``."""
    if x.v + x.e <= y.v - y.e:
        return x
    if y.v + y.e <= x.v - x.e:
        return y
    return Fl(min(x.v, y.v), max(x.e, y.e))


Num = float | Fraction | Fl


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


_FL0 = Fl(0.0)
_tnew = tuple.__new__  # a NamedTuple built without its Python-level __new__


_FR0 = Fraction(0)


def const(v: Num) -> Aff:
    # (Fraction: v * 0 is Fraction(0) whatever v, so the one zero serves; a float's sign of
    # zero follows v's, so it is computed)
    if type(v) is Fl:
        return _tnew(Aff, (v, _FL0))
    return _tnew(Aff, (v, _FR0)) if type(v) is Fraction else Aff(v, v * 0)


# ---- fused guarded-float kernels -------------------------------------------------------
# The guarded cycle (``_one_cycle_fl``) and oracle (``Oracle._float_decide``) spend most of
# their time in Python calls, not arithmetic: an ``Aff`` subtraction was 6-8 calls (the
# NamedTuple ``__new__``, two ``Fl.__sub__``, ``_two_sum``, ``Fl.__init__``). These do the
# same float operations, in the same order, on the two components at once: every value and
# every bound comes out bit for bit as ``Fl``'s operators give it (tests/theory/
# test_chart_cost.py checks them against the operators on values chosen to hit each case).
def _asub(f: Aff, g: Aff) -> Aff:
    """f - g of two forms of guarded floats (``Fl.__sub__`` per component: ``_two_sum`` of
    the negated second operand when both bounds are 0)."""
    x, y = f
    u, w = g
    xv, xe, uv, ue = x.v, x.e, u.v, u.e
    if xe == 0.0 and ue == 0.0:
        nv = -uv
        z = xv + nv
        bb = z - xv
        a = Fl(z, abs((xv - (z - bb)) + (nv - bb)))
    else:
        z = xv - uv
        a = Fl(z, xe + ue + _U * abs(z))
    yv, ye, wv, we = y.v, y.e, w.v, w.e
    if ye == 0.0 and we == 0.0:
        nv = -wv
        z = yv + nv
        bb = z - yv
        return _tnew(Aff, (a, Fl(z, abs((yv - (z - bb)) + (nv - bb)))))
    z = yv - wv
    return _tnew(Aff, (a, Fl(z, ye + we + _U * abs(z))))


def _at(f: Aff, x: Fl) -> Fl:
    """f.at(x) = f.a + f.b * x of guarded floats (``Fl.__mul__``, then ``Fl.__add__``)."""
    a, b = f
    bv, be, xv, xe = b.v, b.e, x.v, x.e
    z = bv * xv
    me = abs(bv) * xe + abs(xv) * be + be * xe + _U * abs(z)
    av, ae = a.v, a.e
    if ae == 0.0 and me == 0.0:
        w = av + z
        bb = w - av
        return Fl(w, abs((av - (w - bb)) + (z - bb)))
    w = av + z
    return Fl(w, ae + me + _U * abs(w))


def _amap(t: Fl, s: Fl, x: Aff) -> Aff:
    """Aff(t + s * x.a, s * x.b): the affine map y -> t + s y applied to a form, in guarded
    floats (``Fl.__mul__``, then ``Fl.__add__``)."""
    a, b = x
    sv, se, av, ae = s.v, s.e, a.v, a.e
    z = sv * av
    me = abs(sv) * ae + abs(av) * se + se * ae + _U * abs(z)
    tv, te = t.v, t.e
    if te == 0.0 and me == 0.0:
        w = tv + z
        bb = w - tv
        first = Fl(w, abs((tv - (w - bb)) + (z - bb)))
    else:
        w = tv + z
        first = Fl(w, te + me + _U * abs(w))
    bv, be = b.v, b.e
    z = sv * bv
    return _tnew(Aff, (first, Fl(z, abs(sv) * be + abs(bv) * se + se * be + _U * abs(z))))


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

    def exact(self) -> Geometry:
        """This guarded geometry (``Fl`` fields, each an exact float input: bound 0) in
        rationals: the same values, exactly."""
        return dataclasses.replace(
            self, **{f: Fraction(getattr(self, f).v) for f in ("vbar", "iaep", "ipep", "c", "vp")},
            a=tuple(Fraction(v.v) for v in self.a))  # fmt: skip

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

        Computed once per geometry (every walk and replay of a cell asks for them) and kept
        on the instance, outside its fields (so not in its equality, hash or ``replace``).
        """
        cached = self.__dict__.get("_segments")
        if cached is not None:
            return cached
        out = self._segments_of()
        object.__setattr__(self, "_segments", out)
        return out

    def _segments_of(self) -> tuple[Segment, ...]:
        a1, a2, a3 = self.a
        k = a3 * self.ur / self.D
        # M2's window ends where L1 reaches (1 - c) IAEP, or with its retraction if c IAEP > D
        # (``docs/exact-spec.md``: clip(c IAEP, 0, D) / u_r; an empty one, IAEP <= 0, is
        # skipped below and M3's ramp is continuous across it)
        win = self.c * self.iaep
        tw = self.T1 if win > self.D else self.Tp + win / self.ur
        ramp = k * (tw - self.Tp)  # M3's ramp at the end of M2's window
        # (ts, te, offset, ramp at ts, slope): PEP = IPEP + offset + ramp. M3's ramp is
        # continuous, so the PEP jumps between two segments exactly where the offsets differ;
        # deciding that on the offsets (inputs), not on two roundings of one ramp value,
        # keeps a zero-height jump from opening at the end of an empty M2 window
        # the same goes for slopes: 0 before Tp, M3's k after it (equal iff a3 = 0)
        ramped = 0 if a3 == 0 else 1
        raw = [
            (self.Tp * 0, self.Tp, a1, k * 0, k * 0, 0),
            (self.Tp, tw, a2, k * 0, k, ramped),
            (tw, self.T1, a2 * 0, ramp, k, ramped),
        ]
        out: list[Segment] = []
        n, off_prev, tag_prev = 0, None, None
        for ts, te, off, r0, slope, tag in raw:
            if not te > ts:
                continue
            p0 = self.ipep + off + r0
            if not out:
                n += 1
                out.append(Segment(ts, te, p0, slope, f"s{n}", None))
                off_prev, tag_prev = off, tag
                continue
            prev = out[-1]
            jump = None
            if off != off_prev:
                n += 1
                jump = f"s{n}"
            same_slope = tag == tag_prev
            off_prev, tag_prev = off, tag
            if jump is None and same_slope:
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

    Guarded floats (``Fl``, ``tol`` unused) decide every comparison as exact arithmetic does:
    in floats when the value is farther from 0 than its error bound, else exactly, by
    replaying the chain of the current cycle in rationals (``exact_form``, set by the caller)
    and evaluating it at the exact probe point. A probe at a breakpoint found by the previous
    probe meets the form that defined it, exactly 0 there: ``tie`` (its ``hi_form``) names it
    by its ordinal and the signs before it (the same decisions: the same computation), and
    its slope decides, as in the exact probe. Roots within each other's bounds are ordered
    exactly once per probe (``settle``).
    """

    def __init__(self, x: Num, lo: Num, hi: Num, tol: float, tie=None):
        self.x, self.lo, self.hi, self.tol = x, lo, hi, tol
        self.guarded = type(x) is Fl
        self.tie, self.hi_form, self.n = tie, None, 0
        self.spent = [0]  # exact work done (``EXACT_BUDGET``; a guarded walk shares one count)
        self.trace: list[int] = []  # guarded: every sign returned, in order (for replays)
        # guarded: exact_form(prefix) -> the exact form (in x0) of the comparison that follows
        # the signs ``prefix`` of the current cycle (set per cycle by the caller); n0: where
        # the current cycle starts in ``trace``
        # (and the exact probe point, to replay the rest of the cycle in one go: _Shadow)
        self.exact_form: Callable[..., Aff] | None = None
        self.n0 = 0
        self._x_exact = None
        # guarded: the roots (hi_form tuples) within the bounds of the nearest one; the
        # initial bound is a float input, its exact form the constant hi
        self.contest = [(0, None, None, lambda: Aff(hi, hi * 0), ())] if self.guarded else []
        # guarded: the roots that may be the greatest below x* (the exact ``lo``), each with
        # a thunk of its exact value; the initial bound is a float input, exact as it is
        self.lo_c: list[tuple[Fl, Callable[[], Fraction]]] = (
            [(lo, lambda: Fraction(lo.v))] if self.guarded else []
        )
        self.lo_floor = lo.v - lo.e if self.guarded else None  # max of their lower ends

    def sign(self, h: Aff) -> int:
        if self.guarded:
            a, b = h
            sg = self._decide(a.v, a.e, b.v, b.e)
            self.trace.append(sg)
            return sg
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

    def sign4(self, av: float, ae: float, bv: float, be: float) -> int:
        """``sign`` of the guarded form (av +- ae) + (bv +- be) x0, given as its floats
        (``_one_cycle_fl`` builds no ``Aff`` for the forms it only compares)."""
        sg = self._decide(av, ae, bv, be)
        self.trace.append(sg)
        return sg

    # ---- guarded floats ----------------------------------------------------------------
    # a form h is passed as the floats of h.a and h.b (value, bound): av, ae, bv, be

    def _decide(self, av: float, ae: float, bv: float, be: float) -> int:
        self.n += 1
        if self.tie is not None and self.tie[0] == self.n and self.tie[4] == tuple(self.trace):
            self._raise_lo(self.x, self.x_exact)  # its root is x* itself
            return 1 if Fl(bv, be) > 0 else -1
        try:
            return self._float_decide(av, ae, bv, be)
        except Undecided:
            # too close to call: the same comparison, its chain redone in rationals
            he = self.exact_form(tuple(self.trace[self.n0 :]), self.x_exact())
            return self._exact_decide(av, bv, he)

    def _float_decide(self, av: float, ae: float, bv: float, be: float) -> int:
        # r = -h.a / h.b if h.b != 0 else None; below = r <= x; v = h.a + h.b * x; and
        # sg = (1 if v > 0 else -1) if v != 0 else sign(h.b): ``Fl``'s operators inlined
        # (the same float operations in the same order, Undecided where they raise it)
        x = self.x
        xv, xe = x.v, x.e
        if not (be == 0.0 or abs(bv) > _SAFETY * be):
            raise Undecided(bv, be)  # h.b != 0 too close to call
        r = None
        below = False
        if bv > 0.0 or bv < 0.0:  # (not ``!= 0``: a NaN compares as Fl's sign does)
            if not abs(bv) > _SAFETY * be:
                raise Undecided("division by a value within its error bound of 0")
            rv = -av / bv
            r = Fl(rv, (ae + abs(rv) * be) / (abs(bv) - be) + _U * abs(rv))
            d, e = rv - xv, r.e + xe  # r <= x
            if not (e == 0.0 or abs(d) > _SAFETY * e):
                raise Undecided(r, x)
            below = not d > 0
        z = bv * xv
        me = abs(bv) * xe + abs(xv) * be + be * xe + _U * abs(z)
        if ae == 0.0 and me == 0.0:
            vv = av + z
            bb = vv - av
            ve = abs((av - (vv - bb)) + (z - bb))
        else:
            vv = av + z
            ve = ae + me + _U * abs(vv)
        if not (ve == 0.0 or abs(vv) > _SAFETY * ve):
            raise Undecided(vv, ve)  # v != 0 too close to call
        if vv > 0.0 or vv < 0.0:
            sg = 1 if vv > 0 else -1
        else:
            sg = (bv > 0) - (bv < 0)
        if below:
            lazy = self._lazy()
            self._raise_lo(r, lambda: -lazy().a / lazy().b)
        elif r is not None:
            gap, slack = r.v - self.hi.v, _SAFETY * (r.e + self.hi.e)
            if gap < -slack:  # clearly the nearest root so far
                self.hi, self.hi_form = r, self._form(av, bv, self._lazy())
                self.contest = [self.hi_form]
            elif gap <= slack:
                # as near as the nearest within the bounds (often the same breakpoint met
                # again): which one ends the piece is settled exactly, once, by ``settle``
                self.hi = fmin(self.hi, r)
                self.contest.append(self._form(av, bv, self._lazy()))
        return sg

    def _form(self, av: float, bv: float, exact: Callable[[], Aff]) -> tuple:
        """A recorded form: (ordinal, a, b, thunk of its exact form in x0, the signs before
        it). The same signs before it mean the same computation, so the same form."""
        return (self.n, av, bv, exact, tuple(self.trace))

    def _lazy(self):
        prefix, f, cache = tuple(self.trace[self.n0 :]), self.exact_form, []

        def exact() -> Aff:
            if not cache:
                cache.append(f(prefix))
            return cache[0]

        return exact

    def settle(self) -> None:
        """Decide exactly which of several roots within each other's bounds is the nearest
        (the end of the piece and the probe point of the next one)."""
        if len(self.contest) > 1:
            best = min(self.contest, key=_root)
            self.hi, self.hi_form, self.contest = _fl(_root(best)), best, [best]

    def _exact_decide(self, av: float, bv: float, he: Aff) -> int:
        self.spent[0] += max(_bits(he.a), _bits(he.b))
        if self.spent[0] > EXACT_BUDGET:
            raise TooCostly(av, bv)
        x = self.x_exact()
        if he.b != 0:
            r = -he.a / he.b
            if r <= x:
                self._raise_lo(_fl(r), lambda: r)
            else:
                self.settle()
                if r < _root(self.contest[0]):
                    self.hi, self.hi_form = _fl(r), self._form(av, bv, lambda: he)
                    self.contest = [self.hi_form]
        sv = _sign_at(he, x)
        return sv if sv else (he.b > 0) - (he.b < 0)

    def _raise_lo(self, r: Fl, exact: Callable[[], Fraction]) -> None:
        """lo = max(lo, r), keeping the candidates that may be the exact maximum (those
        whose interval reaches the greatest lower end so far; pruned when read)."""
        self.lo = fmax(self.lo, r)
        if r.v + r.e >= self.lo_floor:
            self.lo_c.append((r, exact))
            self.lo_floor = max(self.lo_floor, r.v - r.e)

    def exact_bounds(self) -> tuple[Fraction, Fraction]:
        """The exact (lo, hi) of the piece so far: the interval of x0 around x* on which
        every decision taken stays the same, as the exact computation has it."""
        self.lo_c = [(c, f) for c, f in self.lo_c if c.v + c.e >= self.lo_floor]
        return max(f() for _, f in self.lo_c), min(_root(c) for c in self.contest)

    def x_exact(self):
        """The exact probe point: the float itself at the first probe, else the exact root
        of the form that ended the previous piece."""
        if self._x_exact is None:
            self._x_exact = Fraction(self.x.v) if self.tie is None else _root(self.tie)
        return self._x_exact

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


def one_cycle(g: Geometry, segs, x: Aff, prot: bool, orc: Oracle, max_events: int, *,
              corners: bool = True) -> CycleOut:  # fmt: skip
    """Propagate L2 from local time 0 to T1 of one sender cycle (``docs/exact-spec.md``).

    x: L2's position at the sender's onset, affine in x0; prot: its color (True = v_p).
    Returns the state at T1, the onsets and the sequence of pieces hit ("s0" is the IAEP).
    corners: False leaves ``CycleOut.path`` empty on the fast paths, whose callers read no
    path: a guarded probe (``_one_cycle_fl``) and a cycle replayed in rationals for a
    replaying oracle of a short cycle (``orc.short``: ``_one_cycle_q``).

    Two fast paths compute the same thing: a guarded probe (``_one_cycle_fl``) and a
    rational replay (``_one_cycle_q``); the generic loop below is the reference both copy.
    """
    if type(g.iaep) is Fl:
        if type(orc) is Oracle and orc.guarded and type(x[0]) is Fl and type(x[1]) is Fl:
            return _one_cycle_fl(g, segs, x, prot, orc, max_events, corners)
    elif (type(g.iaep) is Fraction and getattr(orc, "short", False) and type(x[0]) is Fraction
          and type(x[1]) is Fraction):  # fmt: skip
        return _one_cycle_q(g, segs, x, prot, orc, max_events, corners)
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


def _one_cycle_fl(g: Geometry, segs, x: Aff, prot: bool, orc: Oracle, max_events: int,
                  corners: bool = True):  # fmt: skip
    """``one_cycle`` of a guarded probe: the same steps, branches and float operations, with
    ``Fl``'s and ``Aff``'s operators written out on the floats (value, bound) of each form
    (``xa, xae, xb, xbe`` is x = (xa +- xae) + (xb +- xbe) x0) and the oracle asked on those
    floats (``Oracle.sign4``, what ``Oracle.lt`` / ``le`` reach); ``Fl`` objects are built
    only for what the cycle returns. So every value, bound, branch and decision is the one
    ``one_cycle`` gives (tests/theory/test_chart_cost.py). Long on purpose: each ``# u = ...``
    block is one ``Aff`` operation of ``one_cycle``'s loop, written out (a helper call per
    operation was most of the cost it removes)."""
    iaep, vp, ur = g.iaep, g.vp, g.ur
    iv, ie, vpv, vpe, urv, ure = iaep.v, iaep.e, vp.v, vp.e, ur.v, ur.e
    sign = orc.sign4
    onsets: list[Onset] = []
    labels: list[str] = []
    ts0 = segs[0].ts
    ta, tae, tb, tbe = ts0.v, ts0.e, 0.0, 0.0
    xa, xae, xb, xbe = x[0].v, x[0].e, x[1].v, x[1].e
    events = 0
    si, at_start, nseg = 0, True, len(segs)
    path = [(ta, tae, tb, tbe, xa, xae, xb, xbe)]
    moved = False  # t changed since the last corner of the path
    rates: dict[int, Fl] = {}
    while si < nseg:
        if moved:
            path.append((ta, tae, tb, tbe, xa, xae, xb, xbe))
            moved = False
        sg = segs[si]
        tev, tee = sg.te.v, sg.te.e
        if events >= max_events:
            labels.append("chatter")
            xa, xae, xb, xbe, prot = iv, ie, 0.0, 0.0, False
            ta, tae, tb, tbe, si, at_start, moved = tev, tee, 0.0, 0.0, si + 1, True, True
            continue
        if prot:
            # u = const(iaep) - x
            if ie == 0.0 and xae == 0.0:
                nv = -xa
                ua = iv + nv
                bb = ua - iv
                uae = abs((iv - (ua - bb)) + (nv - bb))
            else:
                ua = iv - xa
                uae = ie + xae + _U * abs(ua)
            if xbe == 0.0:
                nv = -xb
                ub = 0.0 + nv
                bb = ub - 0.0
                ube = abs((0.0 - (ub - bb)) + (nv - bb))
            else:
                ub = 0.0 - xb
                ube = 0.0 + xbe + _U * abs(ub)
            # w = u.div(vp)
            if not abs(vpv) > _SAFETY * vpe:
                raise Undecided("division by a value within its error bound of 0")
            den = abs(vpv) - vpe
            wa = ua / vpv
            wae = (uae + abs(wa) * vpe) / den + _U * abs(wa)
            wb = ub / vpv
            wbe = (ube + abs(wb) * vpe) / den + _U * abs(wb)
            # h = t + w: t_hit
            if tae == 0.0 and wae == 0.0:
                ha = ta + wa
                bb = ha - ta
                hae = abs((ta - (ha - bb)) + (wa - bb))
            else:
                ha = ta + wa
                hae = tae + wae + _U * abs(ha)
            if tbe == 0.0 and wbe == 0.0:
                hb = tb + wb
                bb = hb - tb
                hbe = abs((tb - (hb - bb)) + (wb - bb))
            else:
                hb = tb + wb
                hbe = tbe + wbe + _U * abs(hb)
            # d = t_hit - te: sign(d) < 0 is orc.lt(t_hit, te)
            if hae == 0.0 and tee == 0.0:
                nv = -tev
                da = ha + nv
                bb = da - ha
                dae = abs((ha - (da - bb)) + (nv - bb))
            else:
                da = ha - tev
                dae = hae + tee + _U * abs(da)
            if hbe == 0.0:
                nv = -0.0
                db = hb + nv
                bb = db - hb
                dbe = abs((hb - (db - bb)) + (nv - bb))
            else:
                db = hb - 0.0
                dbe = hbe + 0.0 + _U * abs(db)
            if sign(da, dae, db, dbe) < 0:
                ta, tae, tb, tbe, moved = ha, hae, hb, hbe, True
                xa, xae, xb, xbe, prot, at_start = iv, ie, 0.0, 0.0, False, False
                labels.append("s0")
                events += 1
                continue
            # u = te - t
            if tee == 0.0 and tae == 0.0:
                nv = -ta
                ua = tev + nv
                bb = ua - tev
                uae = abs((tev - (ua - bb)) + (nv - bb))
            else:
                ua = tev - ta
                uae = tee + tae + _U * abs(ua)
            if tbe == 0.0:
                nv = -tb
                ub = 0.0 + nv
                bb = ub - 0.0
                ube = abs((0.0 - (ub - bb)) + (nv - bb))
            else:
                ub = 0.0 - tb
                ube = 0.0 + tbe + _U * abs(ub)
            # w = u.scale(vp)
            wa = ua * vpv
            wae = abs(ua) * vpe + abs(vpv) * uae + uae * vpe + _U * abs(wa)
            wb = ub * vpv
            wbe = abs(ub) * vpe + abs(vpv) * ube + ube * vpe + _U * abs(wb)
            # y = x + w
            if xae == 0.0 and wae == 0.0:
                ya = xa + wa
                bb = ya - xa
                yae = abs((xa - (ya - bb)) + (wa - bb))
            else:
                ya = xa + wa
                yae = xae + wae + _U * abs(ya)
            if xbe == 0.0 and wbe == 0.0:
                yb = xb + wb
                bb = yb - xb
                ybe = abs((xb - (yb - bb)) + (wb - bb))
            else:
                yb = xb + wb
                ybe = xbe + wbe + _U * abs(yb)
            xa, xae, xb, xbe = ya, yae, yb, ybe
            ta, tae, tb, tbe, si, at_start, moved = tev, tee, 0.0, 0.0, si + 1, True, True
            continue
        tsv, tse, slv, sle, p0v, p0e = sg.ts.v, sg.ts.e, sg.slope.v, sg.slope.e, sg.p0.v, sg.p0.e
        # u = t - sg.ts
        if tae == 0.0 and tse == 0.0:
            nv = -tsv
            ua = ta + nv
            bb = ua - ta
            uae = abs((ta - (ua - bb)) + (nv - bb))
        else:
            ua = ta - tsv
            uae = tae + tse + _U * abs(ua)
        ub, ube = tb, tbe
        # w = u.scale(sg.slope)
        wa = ua * slv
        wae = abs(ua) * sle + abs(slv) * uae + uae * sle + _U * abs(wa)
        wb = ub * slv
        wbe = abs(ub) * sle + abs(slv) * ube + ube * sle + _U * abs(wb)
        # p = const(sg.p0) + w
        if p0e == 0.0 and wae == 0.0:
            pa = p0v + wa
            bb = pa - p0v
            pae = abs((p0v - (pa - bb)) + (wa - bb))
        else:
            pa = p0v + wa
            pae = p0e + wae + _U * abs(pa)
        if wbe == 0.0:
            pb = 0.0 + wb
            bb = pb - 0.0
            pbe = abs((0.0 - (pb - bb)) + (wb - bb))
        else:
            pb = 0.0 + wb
            pbe = 0.0 + wbe + _U * abs(pb)
        # d = x - p: sign(d) <= 0 is orc.le(x, p)
        if xae == 0.0 and pae == 0.0:
            nv = -pa
            da = xa + nv
            bb = da - xa
            dae = abs((xa - (da - bb)) + (nv - bb))
        else:
            da = xa - pa
            dae = xae + pae + _U * abs(da)
        if xbe == 0.0 and pbe == 0.0:
            nv = -pb
            db = xb + nv
            bb = db - xb
            dbe = abs((xb - (db - bb)) + (nv - bb))
        else:
            db = xb - pb
            dbe = xbe + pbe + _U * abs(db)
        if sign(da, dae, db, dbe) <= 0:
            label = sg.jump if (at_start and sg.jump) else sg.line
        else:
            rate = rates.get(si)
            if rate is None:
                rate = rates[si] = ur + sg.slope
            hit = rate > 0
            if hit:
                rv, re = rate.v, rate.e
                # u = x - p
                if xae == 0.0 and pae == 0.0:
                    nv = -pa
                    ua = xa + nv
                    bb = ua - xa
                    uae = abs((xa - (ua - bb)) + (nv - bb))
                else:
                    ua = xa - pa
                    uae = xae + pae + _U * abs(ua)
                if xbe == 0.0 and pbe == 0.0:
                    nv = -pb
                    ub = xb + nv
                    bb = ub - xb
                    ube = abs((xb - (ub - bb)) + (nv - bb))
                else:
                    ub = xb - pb
                    ube = xbe + pbe + _U * abs(ub)
                # w = u.div(rate)
                if not abs(rv) > _SAFETY * re:
                    raise Undecided("division by a value within its error bound of 0")
                den = abs(rv) - re
                wa = ua / rv
                wae = (uae + abs(wa) * re) / den + _U * abs(wa)
                wb = ub / rv
                wbe = (ube + abs(wb) * re) / den + _U * abs(wb)
                # h = t + w: t_hit
                if tae == 0.0 and wae == 0.0:
                    ha = ta + wa
                    bb = ha - ta
                    hae = abs((ta - (ha - bb)) + (wa - bb))
                else:
                    ha = ta + wa
                    hae = tae + wae + _U * abs(ha)
                if tbe == 0.0 and wbe == 0.0:
                    hb = tb + wb
                    bb = hb - tb
                    hbe = abs((tb - (hb - bb)) + (wb - bb))
                else:
                    hb = tb + wb
                    hbe = tbe + wbe + _U * abs(hb)
                # d = t_hit - te
                if hae == 0.0 and tee == 0.0:
                    nv = -tev
                    da = ha + nv
                    bb = da - ha
                    dae = abs((ha - (da - bb)) + (nv - bb))
                else:
                    da = ha - tev
                    dae = hae + tee + _U * abs(da)
                if hbe == 0.0:
                    nv = -0.0
                    db = hb + nv
                    bb = db - hb
                    dbe = abs((hb - (db - bb)) + (nv - bb))
                else:
                    db = hb - 0.0
                    dbe = hbe + 0.0 + _U * abs(db)
                hit = sign(da, dae, db, dbe) < 0
            if not hit:
                # u = te - t
                if tee == 0.0 and tae == 0.0:
                    nv = -ta
                    ua = tev + nv
                    bb = ua - tev
                    uae = abs((tev - (ua - bb)) + (nv - bb))
                else:
                    ua = tev - ta
                    uae = tee + tae + _U * abs(ua)
                if tbe == 0.0:
                    nv = -tb
                    ub = 0.0 + nv
                    bb = ub - 0.0
                    ube = abs((0.0 - (ub - bb)) + (nv - bb))
                else:
                    ub = 0.0 - tb
                    ube = 0.0 + tbe + _U * abs(ub)
                # w = u.scale(ur)
                wa = ua * urv
                wae = abs(ua) * ure + abs(urv) * uae + uae * ure + _U * abs(wa)
                wb = ub * urv
                wbe = abs(ub) * ure + abs(urv) * ube + ube * ure + _U * abs(wb)
                # y = x - w
                if xae == 0.0 and wae == 0.0:
                    nv = -wa
                    ya = xa + nv
                    bb = ya - xa
                    yae = abs((xa - (ya - bb)) + (nv - bb))
                else:
                    ya = xa - wa
                    yae = xae + wae + _U * abs(ya)
                if xbe == 0.0 and wbe == 0.0:
                    nv = -wb
                    yb = xb + nv
                    bb = yb - xb
                    ybe = abs((xb - (yb - bb)) + (nv - bb))
                else:
                    yb = xb - wb
                    ybe = xbe + wbe + _U * abs(yb)
                xa, xae, xb, xbe = ya, yae, yb, ybe
                ta, tae, tb, tbe, si, at_start, moved = tev, tee, 0.0, 0.0, si + 1, True, True
                continue
            # u = t_hit - t
            if hae == 0.0 and tae == 0.0:
                nv = -ta
                ua = ha + nv
                bb = ua - ha
                uae = abs((ha - (ua - bb)) + (nv - bb))
            else:
                ua = ha - ta
                uae = hae + tae + _U * abs(ua)
            if hbe == 0.0 and tbe == 0.0:
                nv = -tb
                ub = hb + nv
                bb = ub - hb
                ube = abs((hb - (ub - bb)) + (nv - bb))
            else:
                ub = hb - tb
                ube = hbe + tbe + _U * abs(ub)
            # w = u.scale(ur)
            wa = ua * urv
            wae = abs(ua) * ure + abs(urv) * uae + uae * ure + _U * abs(wa)
            wb = ub * urv
            wbe = abs(ub) * ure + abs(urv) * ube + ube * ure + _U * abs(wb)
            # y = x - w
            if xae == 0.0 and wae == 0.0:
                nv = -wa
                ya = xa + nv
                bb = ya - xa
                yae = abs((xa - (ya - bb)) + (nv - bb))
            else:
                ya = xa - wa
                yae = xae + wae + _U * abs(ya)
            if xbe == 0.0 and wbe == 0.0:
                nv = -wb
                yb = xb + nv
                bb = yb - xb
                ybe = abs((xb - (yb - bb)) + (nv - bb))
            else:
                yb = xb - wb
                ybe = xbe + wbe + _U * abs(yb)
            xa, xae, xb, xbe = ya, yae, yb, ybe
            ta, tae, tb, tbe, moved = ha, hae, hb, hbe, True
            # u = t - sg.ts
            if tae == 0.0 and tse == 0.0:
                nv = -tsv
                ua = ta + nv
                bb = ua - ta
                uae = abs((ta - (ua - bb)) + (nv - bb))
            else:
                ua = ta - tsv
                uae = tae + tse + _U * abs(ua)
            ub, ube = tb, tbe
            # w = u.scale(sg.slope)
            wa = ua * slv
            wae = abs(ua) * sle + abs(slv) * uae + uae * sle + _U * abs(wa)
            wb = ub * slv
            wbe = abs(ub) * sle + abs(slv) * ube + ube * sle + _U * abs(wb)
            # p = const(sg.p0) + w
            if p0e == 0.0 and wae == 0.0:
                pa = p0v + wa
                bb = pa - p0v
                pae = abs((p0v - (pa - bb)) + (wa - bb))
            else:
                pa = p0v + wa
                pae = p0e + wae + _U * abs(pa)
            if wbe == 0.0:
                pb = 0.0 + wb
                bb = pb - 0.0
                pbe = abs((0.0 - (pb - bb)) + (wb - bb))
            else:
                pb = 0.0 + wb
                pbe = 0.0 + wbe + _U * abs(pb)
            label = sg.line
        events += 1
        # d = const(iaep) - p: sign(d) < 0 is orc.lt(const(iaep), p)
        if ie == 0.0 and pae == 0.0:
            nv = -pa
            da = iv + nv
            bb = da - iv
            dae = abs((iv - (da - bb)) + (nv - bb))
        else:
            da = iv - pa
            dae = ie + pae + _U * abs(da)
        if pbe == 0.0:
            nv = -pb
            db = 0.0 + nv
            bb = db - 0.0
            dbe = abs((0.0 - (db - bb)) + (nv - bb))
        else:
            db = 0.0 - pb
            dbe = 0.0 + pbe + _U * abs(db)
        chat = sign(da, dae, db, dbe) < 0
        onsets.append(Onset(_aff4(ta, tae, tb, tbe), label, chat))
        labels.append(label)
        prot, at_start = True, False
        if chat:
            xa, xae, xb, xbe, prot = iv, ie, 0.0, 0.0, False
            ta, tae, tb, tbe, si, at_start, moved = tev, tee, 0.0, 0.0, si + 1, True, True
    if not corners:  # a probe reads no path: its forms were most of a short cycle's cost
        return CycleOut(_aff4(xa, xae, xb, xbe), prot, tuple(onsets), tuple(labels), ())
    path.append((ta, tae, tb, tbe, xa, xae, xb, xbe))
    out = tuple((_aff4(*c[:4]), _aff4(*c[4:])) for c in path)
    return CycleOut(out[-1][1], prot, tuple(onsets), tuple(labels), out)


def _aff4(av: float, ae: float, bv: float, be: float) -> Aff:
    return _tnew(Aff, (Fl(av, ae), Fl(bv, be)))


def _one_cycle_q(g: Geometry, segs, x: Aff, prot: bool, orc, max_events: int, corners: bool):
    """``one_cycle`` in rationals, for a replaying oracle (``orc.next4``: the comparisons of
    forms given as integers): each form is kept as the numerators and denominators of its
    two coefficients (``xan / xad + xbn / xbd * y``), not reduced, so no ``Fraction`` (a gcd
    and several Python calls per operation) is built between the cycle's start and its
    outputs. Exact arithmetic: every output equals the ``Fraction`` one (values, not
    roundings), and the oracle sees the same comparisons in the same order. Written out as
    ``_one_cycle_fl`` is (one ``# u = ...`` block per ``Aff`` operation of the loop)."""
    iaep, vp, ur = g.iaep, g.vp, g.ur
    in_, id_ = iaep.numerator, iaep.denominator
    vpn_, vpd_ = vp.numerator, vp.denominator
    vpn, vpd = (vpn_, vpd_) if vpn_ > 0 else (-vpn_, -vpd_)  # f / vp = f * (vpd / vpn)
    urn, urd = ur.numerator, ur.denominator
    nx = orc.next4
    onsets: list[Onset] = []
    labels: list[str] = []
    ts0 = segs[0].ts
    tan, tad, tbn, tbd = ts0.numerator, ts0.denominator, 0, 1
    xan, xad, xbn, xbd = x[0].numerator, x[0].denominator, x[1].numerator, x[1].denominator
    events = 0
    si, at_start, nseg = 0, True, len(segs)
    path = [(tan, tad, tbn, tbd, xan, xad, xbn, xbd)]
    moved = False  # t changed since the last corner of the path
    while si < nseg:
        if moved:
            if corners:
                path.append((tan, tad, tbn, tbd, xan, xad, xbn, xbd))
            moved = False
            if max(tad, tbd, xad, xbd).bit_length() > _QBITS:
                tan, tad, tbn, tbd = _qreduce(tan, tad, tbn, tbd)
                xan, xad, xbn, xbd = _qreduce(xan, xad, xbn, xbd)
        sg = segs[si]
        ten, ted = sg.te.numerator, sg.te.denominator
        if events >= max_events:
            labels.append("chatter")
            xan, xad, xbn, xbd, prot = in_, id_, 0, 1, False
            tan, tad, tbn, tbd, si, at_start, moved = ten, ted, 0, 1, si + 1, True, True
            continue
        if prot:
            if vpn == 0:
                raise ZeroDivisionError("Fraction division by zero (vp)")
            # u = const(iaep) - x
            if id_ == xad:
                uan, uad = in_ - xan, id_
            else:
                uan, uad = in_ * xad - xan * id_, id_ * xad
            if 1 == xbd:
                ubn, ubd = 0 - xbn, 1
            else:
                ubn, ubd = 0 * xbd - xbn * 1, 1 * xbd
            # w = u.div(vp)
            wan, wad = uan * vpd, uad * vpn
            wbn, wbd = ubn * vpd, ubd * vpn
            # h = t + w: t_hit
            if tad == wad:
                han, had = tan + wan, tad
            else:
                han, had = tan * wad + wan * tad, tad * wad
            if tbd == wbd:
                hbn, hbd = tbn + wbn, tbd
            else:
                hbn, hbd = tbn * wbd + wbn * tbd, tbd * wbd
            if nx((han, had, hbn, hbd), (ten, ted, 0, 1)) < 0:
                tan, tad, tbn, tbd, moved = han, had, hbn, hbd, True
                xan, xad, xbn, xbd, prot, at_start = in_, id_, 0, 1, False, False
                labels.append("s0")
                events += 1
                continue
            # u = te - t
            if ted == tad:
                uan, uad = ten - tan, ted
            else:
                uan, uad = ten * tad - tan * ted, ted * tad
            if 1 == tbd:
                ubn, ubd = 0 - tbn, 1
            else:
                ubn, ubd = 0 * tbd - tbn * 1, 1 * tbd
            # w = u.scale(vp)
            wan, wad = uan * vpn_, uad * vpd_
            wbn, wbd = ubn * vpn_, ubd * vpd_
            # y = x + w
            if xad == wad:
                yan, yad = xan + wan, xad
            else:
                yan, yad = xan * wad + wan * xad, xad * wad
            if xbd == wbd:
                ybn, ybd = xbn + wbn, xbd
            else:
                ybn, ybd = xbn * wbd + wbn * xbd, xbd * wbd
            xan, xad, xbn, xbd = yan, yad, ybn, ybd
            tan, tad, tbn, tbd, si, at_start, moved = ten, ted, 0, 1, si + 1, True, True
            continue
        ts, sl, p0 = sg.ts, sg.slope, sg.p0
        tsn, tsd, sln, sld = ts.numerator, ts.denominator, sl.numerator, sl.denominator
        p0n, p0d = p0.numerator, p0.denominator
        # u = t - sg.ts
        if tad == tsd:
            uan, uad = tan - tsn, tad
        else:
            uan, uad = tan * tsd - tsn * tad, tad * tsd
        ubn, ubd = tbn, tbd
        # w = u.scale(sg.slope)
        wan, wad = uan * sln, uad * sld
        wbn, wbd = ubn * sln, ubd * sld
        # p = const(sg.p0) + w
        if p0d == wad:
            pan, pad = p0n + wan, p0d
        else:
            pan, pad = p0n * wad + wan * p0d, p0d * wad
        if 1 == wbd:
            pbn, pbd = 0 + wbn, 1
        else:
            pbn, pbd = 0 * wbd + wbn * 1, 1 * wbd
        if nx((xan, xad, xbn, xbd), (pan, pad, pbn, pbd)) <= 0:
            label = sg.jump if (at_start and sg.jump) else sg.line
        else:
            rate = ur + sl
            hit = rate > 0
            if hit:
                rn, rd = rate.numerator, rate.denominator
                # u = x - p
                if xad == pad:
                    uan, uad = xan - pan, xad
                else:
                    uan, uad = xan * pad - pan * xad, xad * pad
                if xbd == pbd:
                    ubn, ubd = xbn - pbn, xbd
                else:
                    ubn, ubd = xbn * pbd - pbn * xbd, xbd * pbd
                # w = u.div(rate)
                wan, wad = uan * rd, uad * rn
                wbn, wbd = ubn * rd, ubd * rn
                # h = t + w: t_hit
                if tad == wad:
                    han, had = tan + wan, tad
                else:
                    han, had = tan * wad + wan * tad, tad * wad
                if tbd == wbd:
                    hbn, hbd = tbn + wbn, tbd
                else:
                    hbn, hbd = tbn * wbd + wbn * tbd, tbd * wbd
                hit = nx((han, had, hbn, hbd), (ten, ted, 0, 1)) < 0
            if not hit:
                # u = te - t
                if ted == tad:
                    uan, uad = ten - tan, ted
                else:
                    uan, uad = ten * tad - tan * ted, ted * tad
                if 1 == tbd:
                    ubn, ubd = 0 - tbn, 1
                else:
                    ubn, ubd = 0 * tbd - tbn * 1, 1 * tbd
                # w = u.scale(ur)
                wan, wad = uan * urn, uad * urd
                wbn, wbd = ubn * urn, ubd * urd
                # y = x - w
                if xad == wad:
                    yan, yad = xan - wan, xad
                else:
                    yan, yad = xan * wad - wan * xad, xad * wad
                if xbd == wbd:
                    ybn, ybd = xbn - wbn, xbd
                else:
                    ybn, ybd = xbn * wbd - wbn * xbd, xbd * wbd
                xan, xad, xbn, xbd = yan, yad, ybn, ybd
                tan, tad, tbn, tbd, si, at_start, moved = ten, ted, 0, 1, si + 1, True, True
                continue
            # u = t_hit - t
            if had == tad:
                uan, uad = han - tan, had
            else:
                uan, uad = han * tad - tan * had, had * tad
            if hbd == tbd:
                ubn, ubd = hbn - tbn, hbd
            else:
                ubn, ubd = hbn * tbd - tbn * hbd, hbd * tbd
            # w = u.scale(ur)
            wan, wad = uan * urn, uad * urd
            wbn, wbd = ubn * urn, ubd * urd
            # y = x - w
            if xad == wad:
                yan, yad = xan - wan, xad
            else:
                yan, yad = xan * wad - wan * xad, xad * wad
            if xbd == wbd:
                ybn, ybd = xbn - wbn, xbd
            else:
                ybn, ybd = xbn * wbd - wbn * xbd, xbd * wbd
            xan, xad, xbn, xbd = yan, yad, ybn, ybd
            tan, tad, tbn, tbd, moved = han, had, hbn, hbd, True
            # u = t - sg.ts
            if tad == tsd:
                uan, uad = tan - tsn, tad
            else:
                uan, uad = tan * tsd - tsn * tad, tad * tsd
            ubn, ubd = tbn, tbd
            # w = u.scale(sg.slope)
            wan, wad = uan * sln, uad * sld
            wbn, wbd = ubn * sln, ubd * sld
            # p = const(sg.p0) + w
            if p0d == wad:
                pan, pad = p0n + wan, p0d
            else:
                pan, pad = p0n * wad + wan * p0d, p0d * wad
            if 1 == wbd:
                pbn, pbd = 0 + wbn, 1
            else:
                pbn, pbd = 0 * wbd + wbn * 1, 1 * wbd
            label = sg.line
        events += 1
        chat = nx((in_, id_, 0, 1), (pan, pad, pbn, pbd)) < 0
        onsets.append(Onset(_q4(tan, tad, tbn, tbd), label, chat))
        labels.append(label)
        prot, at_start = True, False
        if chat:
            xan, xad, xbn, xbd, prot = in_, id_, 0, 1, False
            tan, tad, tbn, tbd, si, at_start, moved = ten, ted, 0, 1, si + 1, True, True
    end = (tan, tad, tbn, tbd, xan, xad, xbn, xbd)
    path = (*path, end) if corners else (end,)
    out = tuple((_q4(*c[:4]), _q4(*c[4:])) for c in path)
    return CycleOut(out[-1][1], prot, tuple(onsets), tuple(labels), out if corners else ())


_QBITS = 2048  # _one_cycle_q reduces its state's fractions when a denominator grows past this


def _qreduce(an: int, ad: int, bn: int, bd: int) -> tuple[int, int, int, int]:
    ga, gb = math.gcd(an, ad), math.gcd(bn, bd)
    return an // ga, ad // ga, bn // gb, bd // gb


def _q4(an: int, ad: int, bn: int, bd: int) -> Aff:
    """The form an / ad + (bn / bd) y in ``Fraction`` (reduced; denominators > 0)."""
    return _tnew(Aff, (Fraction(an, ad), Fraction(bn, bd)))
