"""Closed-form skips over the cycles of a guarded probe that provably repeat one branch.

A probe (``returnmap._probe``) follows one start position x of a piece cycle by cycle; the
decisions of every cycle are taken at x, the piece is the interval around x on which they
stay the same. Once its last cycle took a decision path (the signs of every comparison, the
colour), the cycle on that path is one affine map of L2's state, y -> s y + t, with ``s`` and
``t`` exact rationals (``returnmap._Shadow.cycle``), and every comparison of the cycle is an
affine form c + d y of the state at the cycle's start: the states that take the path form an
interval. If every state x reaches in the next m cycles lies strictly inside it (each form
keeps its recorded sign, never 0), those m cycles take the same path at x, and the state
after j of them is the closed form x* + s^j (y - x*) (y + j t for s = 1).

Where the states can be: for s > 0 the orbit moves monotonically (towards or away from the
fixed point x* = t / (1 - s), or by t a cycle), so its states lie in the hull of the first
and the last. s <= 0 is not skipped: s = 0 makes the next state fixed ("finite" at once),
and no path with s < 0 was even tried in any of 316 chart cells scanned for it (M1, M2, M3
and mixed), so that case (alternating states, roots monotone only per parity) is left to
the cycles that are run rather than kept as code no chart exercises.

The probe's status tests must say "go on" in every skipped cycle, as they would when run.
They are decided on lower bounds at x (the probe's delta, a max over the piece's ends of an
affine |.|, is at least its value at x). With d0 = state after the first skipped cycle -
state now, at x:

- |s|^j |d0| > TOL (not "limit"; > 0, so not "finite" either);
- |state_(j+1) - state_(j+1-p)| = |s|^(j+1-p) |1 + s + ... + s^(p-1)| |d0| > TOL for
  p = 2..8 (not "periodic") where the p cycles back were on this path; where they reach back
  before it, on those states themselves.

Each is monotone in j, so decided at the first and the last skipped cycle. The piece's ends
move as the skipped cycles' comparisons move them: ``returnmap._skipped_roots`` feeds the
extreme ones to the probe's oracle.

Everything is decided in guarded floats (``cycle.Fl``: the exact answer or ``Undecided``),
on enclosures of the exact state at x and of the exact s, t and forms. An ``Undecided`` or a
failed test skips nothing: the probe runs those cycles as before. So the probe's result
(ends, status, cycle count, the forms that end it) is the one iterating gives; how many
cycles to try is only predicted in plain floats, then verified. One exception: a skip takes
fewer exact decisions, so a walk at the edge of ``cycle.EXACT_BUDGET`` can finish guarded
where iterating ran out of budget and fell back to the plain float walk (docs/chart.md).
"""

from __future__ import annotations

import numpy as np

from legjax.theory.cycle import Fl, Undecided, _fl, fmax, fmin

RUN = 1  # cycles on one path before a skip is tried (the look-back is checked directly)
PERIODS = range(2, 9)  # the periods the probe tests (returnmap._probe)
COARSE = 1e-6  # the probe tests periods only while its delta exceeds this


def path_forms(shadow, key) -> tuple:
    """((c, d, sign) as guarded floats, (c, d, sign) float arrays) of every comparison of the
    cycle on decision path ``key`` = (colour, signs); the state y at the cycle start takes
    the path iff sign * (c + d y) > 0 for all of them (sufficient; ties need the slope)."""
    cache = shadow.path_forms
    if key not in cache:
        prot, signs = key
        try:
            forms = shadow.cycle_forms(prot, signs)  # the sides its replay recorded
        except KeyError:
            msg = "the replayed cycle made fewer comparisons than recorded"
            raise AssertionError(msg) from None
        guarded = tuple((_fl(h.a), _fl(h.b), sg) for h, sg in zip(forms, signs, strict=True))
        arr = np.array([[float(h.a), float(h.b), sg] for h, sg in zip(forms, signs,
                                                                       strict=True)])  # fmt: skip
        cache[key] = (guarded, arr.reshape(-1, 3))
    return cache[key]


def _pow(x: Fl, n: int) -> Fl:
    """x**n (n >= 0) by squaring, bounds carried."""
    out, base = Fl(1.0), x
    while n:
        if n & 1:
            out = out * base
        base, n = base * base, n >> 1
    return out


def _predict(s: float, t: float, y0: np.ndarray, forms: np.ndarray, m_max: int,
             tol: float) -> int:  # fmt: skip
    """Plain-float guess of how many cycles from now stay on the path and pass the status
    tests (then verified in guarded floats): the offset of the first predicted failure."""
    i = np.arange(m_max)[:, None]
    if s == 1.0:
        y = y0[None, :] + i * t
    else:
        xs = t / (1 - s)
        y = xs + s**i * (y0[None, :] - xs)
    c, d, sg = forms[:, 0, None, None], forms[:, 1, None, None], forms[:, 2, None, None]
    # states within rounding of a boundary are left to the cycles that are run
    scale = np.abs(c) + np.abs(d * y[None])
    bad = ~np.all(sg * (c + d * y[None]) > 1e-9 * scale, axis=(0, 2))
    d0 = np.max(np.abs((s - 1) * y0 + t))
    delta = np.abs(s) ** i[:, 0] * d0
    bad |= delta <= tol * (1 + 1e-9)
    for p in PERIODS:
        geo = p if s == 1.0 else (s**p - 1) / (s - 1)
        dp = np.abs(s) ** (i[:, 0] + 1.0 - p) * abs(geo) * d0
        bad |= (delta > COARSE * (1 - 1e-9)) & (dp <= tol * (1 + 1e-9))
    hit = np.flatnonzero(bad)
    return m_max if hit.size == 0 else int(hit[0])


def _hull(s: Fl, t: Fl, ends: tuple[Fl, Fl], m: int):
    """Enclosures (lo, hi) of an interval holding every state of the next m cycles from the
    states ``ends`` at the piece's ends (module docstring), or None (not handled)."""
    if s.e == 0.0 and s.v == 1.0:
        last = [y + (m - 1) * t for y in ends]
    elif s > 0:
        xs = t / (1 - s)
        k = _pow(s, m - 1)
        last = [xs + k * (y - xs) for y in ends]
    else:
        return None
    ys = (*ends, *last)
    lo, hi = ys[0], ys[0]
    for y in ys[1:]:
        lo, hi = fmin(lo, y), fmax(hi, y)
    return lo, hi


def _verified(s: Fl, t: Fl, y: Fl, past: tuple[Fl, ...], run: int, forms, m: int,
              tol: float) -> bool:  # fmt: skip
    """The m cycles from now provably take the path at the probe point and pass the probe's
    status tests (module docstring); raises ``Undecided`` where guarded floats cannot tell.

    y: the probe point's state now; past[q - 1]: its state q cycles back (q = 1..7); run:
    the cycles just run on this path (so the closed form holds back to ``run`` cycles ago)."""
    box = _hull(s, t, (y, y), m)
    if box is None:
        return False
    for c, d, sg in forms:
        for v in box:
            h = c + d * v
            if not (h > 0 if sg > 0 else h < 0):
                return False
    d0 = abs((s - 1) * y + t)  # |state after the first skipped cycle - state now|
    a = abs(s)
    last = _pow(a, m - 1)
    if not (d0 > tol and last * d0 > tol):
        return False
    unit = s.e == 0.0 and s.v == 1.0
    xs = None if unit else t / (1 - s)
    sp = [Fl(1.0)]  # s^0 .. s^8
    for _ in PERIODS:
        sp.append(sp[-1] * s)
    geo = Fl(1.0)  # 1 + s + ... + s^(p-1)
    for p in PERIODS:
        geo = geo + sp[p - 1]
        # cycles whose test looks back past the path's start: their states, directly
        first = max(0, p - 1 - run)
        for i in range(min(first, m)):
            if p - 2 - i >= len(past):
                continue  # that state does not exist: the probe does not test this period
            new = y + (i + 1) * t if unit else xs + sp[i + 1] * (y - xs)
            if not abs(new - past[p - 2 - i]) > tol:
                return False
        if first >= m:
            continue
        back = abs(geo) * d0 / abs(sp[p - 1])  # the test at the first skipped cycle
        if not (abs(sp[first]) * back > tol and last * back > tol):
            return False
    return True


def skippable(shadow, key, y: Fl, past: tuple[Fl, ...], run: int, m_max: int,
              tol: float) -> int:  # fmt: skip
    """How many of the next cycles (at most ``m_max``) provably repeat the path ``key`` at
    the probe point and pass the status tests there, from its state ``y`` now and its states
    ``past`` (1..7 cycles back; an enclosure each) after ``run`` cycles on this path; 0 when
    none can be proved (module docstring)."""
    if m_max < 2:
        return 0
    if key not in shadow.rounded:
        m = shadow.cycle(*key)[0]
        shadow.rounded[key] = (_fl(m.a), _fl(m.b))
    t, s = shadow.rounded[key]
    if s.v <= 0.0:  # not handled (module docstring); an s > 0 within its bound is Undecided
        return 0
    # plain-float screen first (most tries fail at once: a finite piece, an orbit leaving
    # the path at the next cycle): no arrays built for them
    sv, tv, yv = s.v, t.v, y.v
    if not abs((sv - 1) * yv + tv) > tol * (1 + 1e-9):
        return 0
    guarded, arr = path_forms(shadow, key)
    for v in (yv, sv * yv + tv):  # the states the first two skipped cycles start from
        for c, d, sg in arr:
            if not sg * (c + d * v) > 1e-9 * (abs(c) + abs(d * v)):
                return 0
    try:
        m = _predict(s.v, t.v, np.array([y.v]), arr, m_max, tol)
        if m < 2:
            return 0
    except (ZeroDivisionError, OverflowError, FloatingPointError):
        return 0
    for k in (m, m - 1):  # the guess, then one less (a state within rounding of an end)
        try:
            if k >= 2 and _verified(s, t, y, past, run, guarded, k, tol):
                return k
        except (Undecided, ZeroDivisionError, OverflowError, FloatingPointError):
            continue
    return 0
