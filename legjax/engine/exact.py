"""Exact event-driven integration of a one-way pair (``integrate.method = "exact"``).

Normative: ``docs/exact-spec.md``. There is no time step: the sender L1 is uncoupled, so its
cycle is known in closed form (protraction onsets at ``t = k T1``), and the receiver's PEP over
one cycle is three linear pieces in local time (segments 0, 1, 2: L1 protracting, L1 inside
M2's window, rest of L1's retraction; eqs. 5, 7, 12, 13). Between events L2's position is
linear in time too, so each event time is the root of a linear equation:

- a protracting L2 reaches the IAEP after ``(iaep - x) / v_p``;
- a retracting L2 meets the PEP after ``(x - pep) / (u_r + slope)``, or at once (a segment
  start at which the PEP jumps up past ``x``: M2's shadowing, Fig. 1B);
- otherwise the segment ends first, and the check is repeated at the next segment's start.

``one_cycle`` propagates one L1 cycle in its own local time ``s in [0, T1)`` (so no time error
accumulates over cycles) with a ``lax.while_loop`` over events; ``run_one`` loops over cycles
with a static count and accumulates the circular phase statistics of the window cycles;
``run_batch`` is its vmap over runs, and ``run_chunks`` shards chunks of runs over the local
devices with the Euler engine's helpers (``simulate.sharded_jit``, ``simulate.map_chunks``).

Couplings are general: ``a = (a1, a2, a3)`` per run (a pair config has one nonzero entry, a
combined mechanism several).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from legjax.engine import simulate

MAX_EVENTS = 64  # default per-cycle switch budget (``integrate.max_events``)
# event times within this many ulps of T1 before a segment end are ties: the event is the next
# segment's (``_cycle``); well below any gap the dynamics makes (measured ties: a few ulps)
TIE_ULPS = 64


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ExactParams:
    """Parameters of one run of the exact pair engine; swept quantities are array leaves.

    ur: () float, retraction speed ``u_r = vbar * v_p`` of both legs (``v_r = -u_r``).
    a: (3,) float, coupling strengths ``(a1, a2, a3)`` of M1, M2, M3 from L1 to L2.
    vp, iaep, ipep, c: static floats (protraction speed, IAEP, IPEP, M2 window constant).
    max_events: static int, switches (either kind) processed per cycle before the rest of the
        cycle is handled as chatter (``docs/exact-spec.md``).
    """

    ur: jax.Array
    a: jax.Array
    vp: float = dataclasses.field(default=1.0, metadata=dict(static=True))
    iaep: float = dataclasses.field(default=1.0, metadata=dict(static=True))
    ipep: float = dataclasses.field(default=-1.0, metadata=dict(static=True))
    c: float = dataclasses.field(default=0.1, metadata=dict(static=True))
    max_events: int = dataclasses.field(default=MAX_EVENTS, metadata=dict(static=True))


def params(
    vbar,
    a,
    *,
    vp: float = 1.0,
    iaep: float = 1.0,
    ipep: float = -1.0,
    c: float = 0.1,
    max_events: int = MAX_EVENTS,
    dtype: str = "float64",
) -> ExactParams:
    """``ExactParams`` from the paper's quantities: vbar () or (runs,) normalized speed,
    a (3,) or (runs, 3) couplings (a1, a2, a3); the leaves get ``dtype``."""
    ur = np.asarray(np.asarray(vbar, np.float64) * vp, dtype)
    return ExactParams(
        ur=ur, a=np.asarray(a, dtype), vp=vp, iaep=iaep, ipep=ipep, c=c, max_events=max_events
    )


class Cycle(NamedTuple):
    """L2 over one cycle of L1 (local time ``s in [0, T1)``); all scalars.

    x, prot: L2's state at the end of the cycle (the next onset of L1), float / bool.
    onsets: int32, protraction onsets of L2 in the cycle (chatter onsets included).
    first: float, local time of the first onset (config time units), NaN when none.
    defined: bool, exactly one onset and no chatter: the cycle has a phase ``first / T1``.
    chatter: int32, onsets with the PEP above the AEP, plus one if the cycle ran out of
        ``max_events``.
    events: int32, switches processed (either kind).
    """

    x: jax.Array
    prot: jax.Array
    onsets: jax.Array
    first: jax.Array
    defined: jax.Array
    chatter: jax.Array
    events: jax.Array


class ExactResult(NamedTuple):
    """Per-run results (batched: leading ``runs`` axis), field-compatible with
    ``simulate.RunResult`` for ``io.make_cube`` (P = 1 phased leg, L = 2 legs).

    phase: (1,) float in [0, 1), circular mean relative phase of L2, NaN when no window
        cycle was defined.
    resultant: (1,) float, mean resultant length, NaN when no window cycle was defined.
    cycles, undefined: (1,) int32, window cycles with / without a defined phase.
    onsets: (2,) int32, protraction onsets of L1 and L2 in the window cycles (L1: one per
        window cycle, the onset that opens it).
    chatter: () int32, chatter onsets in the window cycles (``Cycle.chatter`` summed).
    x, prot: (2,) state at the end of the last window cycle (L1 at IPEP, protracting).
    """

    phase: jax.Array
    resultant: jax.Array
    cycles: jax.Array
    undefined: jax.Array
    onsets: jax.Array
    chatter: jax.Array
    x: jax.Array
    prot: jax.Array


class _Seg(NamedTuple):
    """The PEP of L2 over one cycle: ``pep(s) = pep0[j] + slope[j] * (s - bounds[j])`` on
    segment ``j``'s ``[bounds[j], bounds[j + 1])``."""

    bounds: jax.Array  # (4,) 0, Tp, Tp + w, T1
    pep0: jax.Array  # (3,)
    slope: jax.Array  # (3,)
    t1: jax.Array  # ()


def period(vbar, vp: float, iaep: float, ipep: float):
    """Period ``T1 = D / v_p + D / (vbar v_p)`` of an uncoupled leg (config time units), in
    the precision of ``vbar`` and in the order the engine computes it."""
    d = abs(iaep - ipep)
    return d / vp + d / (vbar * vp)


def _segments(p: ExactParams, dtype) -> _Seg:
    d = abs(p.iaep - p.ipep)
    ur = p.ur
    tp = jnp.asarray(d / p.vp, dtype)
    # L1 is inside M2's window (1 - c) IAEP <= x1 <= IAEP for c IAEP / u_r after its AEP; the
    # clip keeps the window inside the retraction (empty if IAEP <= 0, all of it if the
    # window reaches below the IPEP), as the Euler engine's position test would have it.
    w = jnp.asarray(min(max(p.c * p.iaep, 0.0), d), dtype) / ur
    t1 = tp + jnp.asarray(d, dtype) / ur
    a1, a2, a3 = p.a[0], p.a[1], p.a[2]
    slope = a3 * ur / jnp.asarray(d, dtype)  # M3 = (IAEP - x1) / D rises at u_r / D
    ipep = jnp.asarray(p.ipep, dtype)
    zero = jnp.zeros((), dtype)
    return _Seg(
        bounds=jnp.stack([zero, tp, tp + w, t1]),
        pep0=jnp.stack([ipep + a1, ipep + a2, ipep + slope * w]),
        slope=jnp.stack([zero, slope, slope]),
        t1=t1,
    )


class _Ev(NamedTuple):
    """Carry of the event loop of one cycle."""

    s: jax.Array  # () local time
    seg: jax.Array  # () int32 current segment; 3 = cycle done
    x: jax.Array
    prot: jax.Array
    pinned: jax.Array  # () bool, chattering: held at (IAEP, retracting) until the segment end
    events: jax.Array
    onsets: jax.Array
    first: jax.Array
    chatter: jax.Array
    free: jax.Array  # () bool, L2 has moved as an uncoupled leg so far (``_cycle``)


def _cycle(x, prot, p: ExactParams, g: _Seg, active) -> tuple[Cycle, jax.Array]:
    """``one_cycle`` with the segments ``g`` precomputed (they are the same every cycle); an
    inactive cycle (``active`` False) processes nothing and returns the state unchanged, at
    the cost of one loop test, so a run with fewer cycles than the batch's static count
    costs little more than its own.

    Also returns ``free`` (() bool): every switch of the cycle is one an uncoupled leg makes,
    an AEP or an onset where the PEP is the IPEP itself (a segment with ``pep == ipep``
    exactly, met from at or above it), L2 starts in [IPEP, IAEP] and never retracts below
    the IPEP. L2 then moves as an uncoupled leg for the whole cycle, whose period is exactly
    ``T1``: in exact arithmetic the cycle ends in the state it started from (an identity
    piece of Sigma), whatever rounding the float arithmetic of the cycle leaves."""
    dtype = x.dtype
    ur, vp, iaep = p.ur, jnp.asarray(p.vp, dtype), jnp.asarray(p.iaep, dtype)
    ipep = jnp.asarray(p.ipep, dtype)
    inf = jnp.asarray(jnp.inf, dtype)
    tie = jnp.asarray(TIE_ULPS * np.finfo(dtype).eps, dtype) * g.t1
    i32 = jnp.int32

    def body(e: _Ev) -> _Ev:
        # Three-way selects, not gathers: under vmap a dynamic index becomes a gather per
        # iteration, which XLA:CPU runs far slower than elementwise selects.
        s0, s1 = e.seg == 0, e.seg == 1
        pick = lambda v: jnp.where(s0, v[0], jnp.where(s1, v[1], v[2]))  # noqa: E731
        lo = pick(g.bounds)
        hi = jnp.where(s0, g.bounds[1], jnp.where(s1, g.bounds[2], g.bounds[3]))
        sl = pick(g.slope)
        pep0 = pick(g.pep0)
        pep = pep0 + sl * (e.s - lo)
        tau_seg = hi - e.s
        tau_aep = jnp.maximum((iaep - e.x) / vp, 0)
        closing = ur + sl  # the gap x - pep shrinks at u_r + slope
        meets = closing > 0
        tau_pep = jnp.where(
            e.x <= pep, 0, jnp.where(meets, (e.x - pep) / jnp.where(meets, closing, 1), inf)
        )
        tau = jnp.where(e.prot, tau_aep, tau_pep)
        # An event at exactly the segment end belongs to the next segment (found by the
        # check at its start), hence the strict inequality; "exactly" up to the rounding of
        # the times (``TIE_ULPS``), so that structural ties are decided as the spec decides
        # them, not by rounding (L2 released from the IAEP at Tp with L1 reaches the IPEP
        # exactly at T1: M1 above D).
        due = ~e.pinned & (tau < tau_seg - tie)
        switch = due & (e.events < p.max_events)
        give_up = due & (e.events >= p.max_events)
        onset = switch & ~e.prot
        # A meeting inside a segment happens at x = pep <= IAEP; only a PEP that jumps above
        # the AEP at a segment start (or one that L2 meets at its AEP) makes chatter.
        chat = onset & (pep + sl * tau > iaep)
        # The switches of an uncoupled leg: AEPs, and onsets at a PEP that is the IPEP.
        at_ipep = (sl == 0) & (pep0 == ipep) & (e.x >= pep)
        free_sw = ~onset | (at_ipep & ~chat)

        x_move = jnp.where(e.pinned, e.x, e.x + jnp.where(e.prot, vp, -ur) * tau_seg)
        x_sw = jnp.where(e.prot | chat, iaep, e.x - ur * tau)
        x_new = jnp.where(switch, x_sw, jnp.where(give_up, iaep, x_move))
        prot_new = jnp.where(switch, ~e.prot & ~chat, jnp.where(give_up, False, e.prot))
        return _Ev(
            s=jnp.where(switch, e.s + tau, jnp.where(give_up, g.t1, hi)),
            seg=jnp.where(switch, e.seg, jnp.where(give_up, 3, e.seg + 1)).astype(i32),
            x=x_new,
            prot=prot_new,
            pinned=jnp.where(switch, chat, False),
            events=e.events + switch.astype(i32),
            onsets=e.onsets + onset.astype(i32),
            first=jnp.where(onset & (e.onsets == 0), e.s + tau, e.first),
            chatter=e.chatter + (chat | give_up).astype(i32),
            free=e.free
            & jnp.where(switch, free_sw, ~give_up & (e.pinned | e.prot | (x_move >= ipep))),
        )

    # Every iteration either processes a switch (at most max_events) or ends a segment (3),
    # so the loop runs at most max_events + 3 times: nothing loops forever.
    e = _Ev(
        s=jnp.zeros((), dtype), seg=jnp.where(active, 0, 3).astype(i32), x=x, prot=prot,
        pinned=jnp.asarray(False), events=i32(0), onsets=i32(0),
        first=jnp.asarray(jnp.nan, dtype), chatter=i32(0),
        # an uncoupled leg returns to its start after T1 only from its own cycle: not from
        # below the IPEP, where a coupling can leave L2 (M1 under -D/vbar: a whole cycle
        # of protraction from there, no switch at all, is not the identity)
        free=(x >= ipep) & (x <= iaep),
    )  # fmt: skip
    e = jax.lax.while_loop(lambda e: e.seg < 3, body, e)
    cyc = Cycle(
        x=e.x, prot=e.prot, onsets=e.onsets, first=e.first,
        # A chatter onset stands for infinitely many onsets at one instant: undefined.
        defined=(e.onsets == 1) & (e.chatter == 0), chatter=e.chatter, events=e.events,
    )  # fmt: skip
    return cyc, e.free


def one_cycle(x, prot, p: ExactParams) -> Cycle:
    """Propagate L2 over one cycle of L1, from L1's protraction onset to the next.

    x: () float, L2's position at the start (config units); prot: () bool, protracting.
    p: ``ExactParams`` of one run. Returns a ``Cycle`` (end state, onsets, first onset time).
    With ``first`` divided by ``period(...)`` this is one step of the first return map Sigma
    and of the relative phase map (paper Sect. 3).
    """
    x = jnp.asarray(x, jnp.result_type(p.ur))
    return _cycle(x, jnp.asarray(prot), p, _segments(p, x.dtype), True)[0]


# Default longest orbit the shortcut detects (``max_period``; 0 = off). 1: on the dense M1 grid
# periods 2-4 settle no further run and cost about twice as much (docs/performance.md).
MAX_PERIOD = 1
MIN_LANES = 64  # smallest compacted batch of the event loop (``_cascade``)
# Lanes per device of the run queue (``_queue``) that ``run_chunks`` uses: on the dense M1
# grid 1,024 beat 512 and 2,048 (docs/performance.md).
LANES = 1024


class _Out(NamedTuple):
    """What the statistics take from one cycle of every run of a batch (``_loop``)."""

    x_end: jax.Array
    prot_end: jax.Array
    onsets: jax.Array
    chatter: jax.Array
    defined: jax.Array
    cos: jax.Array
    sin: jax.Array


class _Past(NamedTuple):
    """Stored cycles of every run, ``(runs, P)`` leaves, slot ``j`` the cycle ``j + 1``
    cycles back: its start state (``xbits``: the bits of ``x``, so that -0.0 and 0.0
    differ) and the cycle's ``_Out`` (its end state and what the statistics take)."""

    xbits: jax.Array
    prot: jax.Array
    out: _Out


def _bits(x):
    return jax.lax.bitcast_convert_type(x, jnp.int32 if x.dtype == jnp.float32 else jnp.int64)


def _replay(x, prot, past: _Past):
    """``period`` ((runs,) int32, 0 = none): the smallest ``p`` such that the state ``(x,
    prot)`` at this cycle's start equals, bit for bit, the start state of the stored cycle
    ``p`` cycles back.

    The cycle is a pure function of its start state (``_cycle``: the same segments,
    parameters and arithmetic every cycle), so such a match makes the float loop periodic
    with period ``p`` from here on: every later cycle ``k`` repeats, bit for bit, the stored
    cycle ``k - p ceil((k - K + 1) / p)`` (K this cycle). No tolerance is involved."""
    match = (past.xbits == _bits(x)[:, None]) & (past.prot == prot[:, None])
    # the most recent match wins: its slot is the first True (argmax of a bool array)
    return jnp.where(jnp.any(match, axis=1), jnp.argmax(match, axis=1) + 1, 0).astype(jnp.int32)


class _Lanes(NamedTuple):
    """Carry of ``_loop`` per run: the state at the next cycle's start, the window sums, the
    stored cycles and, once the run is periodic, the cycle it was found at and the period."""

    x: jax.Array
    prot: jax.Array
    acc: tuple  # s_cos, s_sin, cycles, undefined, on1, on2, chatter
    past: _Past
    settled: jax.Array  # () int32 cycle K at which the shortcut took over, -1 none
    period: jax.Array  # () int32, 0 none


def _events(x, prot, p: ExactParams, g: _Seg, active, snap_free: bool) -> _Out:
    """One cycle of every run through the event loop (``_cycle`` vmapped), reduced to
    ``_Out``. ``snap_free``: an uncoupled cycle (``_cycle``'s ``free``) ends exactly where it
    started, so its end state is taken as the start state, not the float one, which can drift
    by an ulp a cycle on Sigma's identity pieces (the next cycle then repeats this one bit for
    bit). A float end state in the other mode means that rounding put an onset on the wrong
    side of a cycle boundary (L2 at the IPEP at s = 0 or T1): that cycle is not snapped."""
    cyc, free = jax.vmap(_cycle)(x, prot, p, g, active)
    ang = (2 * math.pi) * (cyc.first / g.t1)
    x_end = jnp.where(free & (cyc.prot == prot), x, cyc.x) if snap_free else cyc.x
    return _Out(x_end, cyc.prot, cyc.onsets, cyc.chatter, cyc.defined, jnp.cos(ang),
                jnp.sin(ang))  # fmt: skip


def _step(k, ln: _Lanes, p: ExactParams, g: _Seg, k_lo, k_hi, n, mask, max_period: int):
    """Cycle ``k`` (() or per run) of the runs in ``mask`` (the others are left as they are)
    through the event loop. A run whose state at
    the next cycle start repeats a stored start state (``_replay``) is frozen there, at cycle
    ``k + 1`` (``settled``, ``period``; ``_fill`` adds the rest of its window), if that cycle
    is one it would run (``k + 1 <= k_hi``, ``k + 1 < n``): the test at the end of this cycle
    is the one the next cycle's start would make, one loop iteration earlier."""
    run = mask
    idle = _Out(ln.x, ln.prot, jnp.zeros_like(ln.settled), jnp.zeros_like(ln.settled),
                jnp.zeros_like(ln.prot), jnp.zeros_like(ln.x), jnp.zeros_like(ln.x))  # fmt: skip
    ev = functools.partial(_events, snap_free=max_period > 0)
    cur = jax.lax.cond(jnp.any(run), ev, lambda *a: idle, ln.x, ln.prot, p, g, run)
    win = run & (k >= k_lo)
    ok = win & cur.defined
    s_cos, s_sin, cycles, undefined, on1, on2, chatter = ln.acc
    i32 = jnp.int32
    acc = (
        s_cos + jnp.where(ok, cur.cos, 0), s_sin + jnp.where(ok, cur.sin, 0),
        cycles + ok.astype(i32), undefined + (win & ~cur.defined).astype(i32),
        on1 + win.astype(i32), on2 + jnp.where(win, cur.onsets, 0),
        chatter + jnp.where(win, cur.chatter, 0),
    )  # fmt: skip
    x = jnp.where(run, cur.x_end, ln.x)
    prot = jnp.where(run, cur.prot_end, ln.prot)
    past, settled, period = ln.past, ln.settled, ln.period
    if max_period:
        new = _Past(_bits(ln.x), ln.prot, cur)
        shifted = jax.tree_util.tree_map(
            lambda a, v: jnp.concatenate([v[:, None], a[:, :-1]], axis=1), past, new
        )
        past = jax.tree_util.tree_map(lambda a, b: jnp.where(run[:, None], a, b), shifted, past)
        nxt = _replay(x, prot, past)
        hit = run & (nxt > 0) & (k + 1 <= k_hi) & (k + 1 < n)
        settled, period = jnp.where(hit, k + 1, settled), jnp.where(hit, nxt, period)
    return _Lanes(x=x, prot=prot, acc=acc, past=past, settled=settled, period=period)


def _cascade(k, ln: _Lanes, p, g, k_lo, k_hi, n, sizes: tuple[int, ...], max_period: int):
    """Cycles ``k .. n - 1`` of the runs of ``ln`` (``_step``), while more than ``sizes[0]``
    of them still need the event loop (not yet periodic, window not over); then the ones that
    do are gathered into a batch of ``sizes[0]`` lanes, which goes on the same way with
    ``sizes[1:]`` and is scattered back at the end (lane compaction: a few slow runs do not
    keep the event loop running over the whole batch). Returns ``(k, ln)``."""
    need = lambda k, ln: (ln.period == 0) & (k <= k_hi)  # noqa: E731
    floor = sizes[0] if sizes else 0

    def cond(c):
        k, ln = c
        return (k < n) & (jnp.sum(need(k, ln)) > floor)

    def body(c):
        k, ln = c
        return k + 1, _step(k, ln, p, g, k_lo, k_hi, n, need(k, ln), max_period)

    k, ln = jax.lax.while_loop(cond, body, (k, ln))
    if not sizes:
        return k, ln
    m = ln.x.shape[0]
    (idx,) = jnp.nonzero(need(k, ln), size=sizes[0], fill_value=m)  # m: out of range
    take = lambda a: a.at[idx].get(mode="fill", fill_value=0)  # noqa: E731
    sub = jax.tree_util.tree_map(take, (ln, p, g, k_lo, k_hi))
    # Filler lanes get k_hi = -1 (never active) and are dropped when scattered back.
    sub = (*sub[:4], jnp.where(idx < m, sub[4], -1))
    k, out = _cascade(k, *sub, n, sizes[1:], max_period)
    return k, jax.tree_util.tree_map(lambda a, b: a.at[idx].set(b, mode="drop"), ln, out)


def _fill(ln: _Lanes, k_lo, k_hi, max_period: int) -> _Lanes:
    """The rest of the window of every frozen run in closed form from its period: a run
    found periodic at cycle K with period p repeats, in cycle ``k >= K``, its stored cycle
    ``K - p + i`` with ``i = (k - K) mod p`` (slot ``p - 1 - i``); the window cycles
    ``max(K, k_lo) <= k <= k_hi`` of each residue ``i`` are counted exactly and added as
    count x that cycle's terms. The end state is that of the cycle repeated at ``k_hi``."""
    K, per = ln.settled, jnp.maximum(ln.period, 1)
    frozen = ln.period > 0
    lo = jnp.maximum(K, k_lo) - K  # window cycles t = k - K in [lo, hi]
    hi = k_hi - K
    i32 = jnp.int32
    s_cos, s_sin, cycles, undefined, on1, on2, chatter = ln.acc
    x, prot = ln.x, ln.prot
    e = ln.past.out  # (runs, P) leaves, slot j on axis 1
    col = lambda a: a[:, None]  # noqa: E731
    j = jnp.arange(max_period, dtype=i32)[None, :]
    i = col(per) - 1 - j  # residue of slot j
    use = col(frozen) & (j < col(per))
    cnt = jnp.where(use, jnp.maximum((col(hi) - i) // col(per) - (col(lo) - 1 - i) // col(per),
                                     0), 0)  # fmt: skip
    n_ok = jnp.where(e.defined, cnt, 0)
    d_cos = jnp.where(n_ok > 0, n_ok.astype(x.dtype) * e.cos, 0)
    d_sin = jnp.where(n_ok > 0, n_ok.astype(x.dtype) * e.sin, 0)
    for k in range(max_period):  # float sums slot by slot, in the order of the stored cycles
        s_cos, s_sin = s_cos + d_cos[:, k], s_sin + d_sin[:, k]
    cycles = cycles + jnp.sum(n_ok, axis=1, dtype=i32)
    undefined = undefined + jnp.sum(cnt - n_ok, axis=1, dtype=i32)
    on1 = on1 + jnp.sum(cnt, axis=1, dtype=i32)
    on2 = on2 + jnp.sum(cnt * e.onsets, axis=1, dtype=i32)
    chatter = chatter + jnp.sum(cnt * e.chatter, axis=1, dtype=i32)
    end = use & (i == col(jnp.mod(hi, per)))  # the slot repeated at k_hi: at most one
    at = jnp.argmax(end, axis=1)[:, None]
    hit = jnp.any(end, axis=1)
    x = jnp.where(hit, jnp.take_along_axis(e.x_end, at, axis=1)[:, 0], x)
    prot = jnp.where(hit, jnp.take_along_axis(e.prot_end, at, axis=1)[:, 0], prot)
    acc = (s_cos, s_sin, cycles, undefined, on1, on2, chatter)
    return ln._replace(x=x, prot=prot, acc=acc)


class _Queue(NamedTuple):
    """Carry of ``_queue``: a buffer of ``W`` lanes, each holding one run (``r``, ``m`` =
    empty) at its own next cycle ``k``, the next run to start and the results so far."""

    ln: _Lanes  # (W,) leaves
    k: jax.Array  # (W,) int32
    r: jax.Array  # (W,) int32
    fin: jax.Array  # (W, 5) the lane's float inputs: x0, ur, a1, a2, a3
    iin: jax.Array  # (W, 2) int32: k_lo, k_hi
    head: jax.Array  # () int32, first run not yet started
    out_f: jax.Array  # (m, 3) s_cos, s_sin, x of the finished runs
    out_i: jax.Array  # (m, 7) int32 cycles, undefined, on1, on2, chatter, prot, settled


def _fresh(x, prot, slots: int) -> _Lanes:
    """``_Lanes`` at cycle 0 of runs starting from ``(x, prot)`` ((W,) each)."""
    zi, zf, no = jnp.zeros(x.shape, jnp.int32), jnp.zeros_like(x), jnp.zeros_like(prot)
    nan_bits = jnp.full((x.shape[0], slots), _bits(jnp.asarray(jnp.nan, x.dtype)))  # no match
    zs = lambda a: jnp.zeros((x.shape[0], slots), a.dtype)  # noqa: E731
    past = _Past(nan_bits, zs(no), _Out(zs(zf), zs(no), zs(zi), zs(zi), zs(no), zs(zf), zs(zf)))
    return _Lanes(x, prot, (zf, zf, zi, zi, zi, zi, zi), past, zi - 1, zi)


def _queue(x, prot, p: ExactParams, k_lo, k_hi, n_cycles: int, max_period: int, lanes: int):
    """``_loop`` with a fixed buffer of ``lanes`` lanes fed from a queue of the batch's runs
    (so one compiled shape, whatever the batch): each iteration runs one cycle (``_step``) of
    every lane that needs it, each lane at its own cycle; a run that is done (periodic, or
    its window over) is retired (``_fill``, then its sums scattered to the results) and its
    lane refilled with the next run, whenever an eighth of the lanes are idle (or all are).
    The per-run arithmetic is ``_loop``'s, cycle for cycle: the results are the same, bit
    for bit; only the order in which runs are visited differs."""
    dtype, m, w = x.dtype, x.shape[0], lanes
    i32 = jnp.int32
    slots = max(max_period, 1)
    fin_all = jnp.concatenate([x[:, None], p.ur[:, None], p.a], axis=1)
    iin_all = jnp.stack([prot.astype(i32), k_lo, k_hi], axis=1)

    def keep(c: _Queue):  # lanes whose run still needs a cycle (``_loop``'s ``need``)
        return (c.r < m) & (c.ln.period == 0) & (c.k <= c.iin[:, 1]) & (c.k < n_cycles)

    def refill(c: _Queue) -> _Queue:
        busy = keep(c)
        done = (c.r < m) & ~busy
        ln = _fill(c.ln, c.iin[:, 0], c.iin[:, 1], max_period) if max_period else c.ln
        s_cos, s_sin, cycles, undefined, on1, on2, chatter = ln.acc
        at = jnp.where(done, c.r, m)  # m: dropped
        out_f = c.out_f.at[at].set(jnp.stack([s_cos, s_sin, ln.x], axis=1), mode="drop")
        res_i = jnp.stack([cycles, undefined, on1, on2, chatter, ln.prot.astype(i32),
                           ln.settled], axis=1)  # fmt: skip
        out_i = c.out_i.at[at].set(res_i, mode="drop")
        free = ~busy
        idx = c.head + jnp.cumsum(free, dtype=i32) - 1
        new = free & (idx < m)
        src = jnp.where(new, idx, m)
        fin = fin_all.at[src].get(mode="fill", fill_value=0)
        got = iin_all.at[src].get(mode="fill", fill_value=0)
        init = _fresh(fin[:, 0], got[:, 0] > 0, slots)
        sel = lambda a, b: jnp.where(new.reshape((w,) + (1,) * (a.ndim - 1)), a, b)  # noqa: E731
        # Of the stored cycles only the start-state bits are reset (NaN never matches): the
        # other slots are read only up to a match, and every slot up to it was pushed by the
        # lane's own run. Each reset is an XLA fusion to compile (about 8 % of the program).
        lane = c.ln._replace(
            x=sel(init.x, c.ln.x), prot=sel(init.prot, c.ln.prot),
            acc=tuple(jnp.where(new, 0, a) for a in c.ln.acc),
            past=c.ln.past._replace(xbits=sel(init.past.xbits, c.ln.past.xbits)),
            settled=jnp.where(new, -1, c.ln.settled), period=jnp.where(new, 0, c.ln.period),
        )  # fmt: skip
        return _Queue(
            ln=lane, k=jnp.where(new, 0, c.k), r=jnp.where(new, idx, jnp.where(free, m, c.r)),
            fin=jnp.where(new[:, None], fin, c.fin), iin=jnp.where(new[:, None], got[:, 1:], c.iin),
            head=jnp.minimum(c.head + jnp.sum(free, dtype=i32), m).astype(i32), out_f=out_f,
            out_i=out_i,
        )  # fmt: skip

    def body(c: _Queue) -> _Queue:
        busy = keep(c)
        # Refilling costs a gather and a scatter: batch it (an eighth of the lanes idle).
        idle = jnp.sum(~busy, dtype=i32)
        c = jax.lax.cond(~jnp.any(busy) | ((c.head < m) & (idle * 8 >= w)), refill,
                         lambda c: c, c)  # fmt: skip
        busy = keep(c)
        q = dataclasses.replace(p, ur=c.fin[:, 1], a=c.fin[:, 2:])
        g = jax.vmap(lambda q: _segments(q, dtype))(q)
        ln = _step(c.k, c.ln, q, g, c.iin[:, 0], c.iin[:, 1], n_cycles, busy, max_period)
        return c._replace(ln=ln, k=jnp.where(busy, c.k + 1, c.k))

    c = _Queue(
        ln=_fresh(jnp.zeros(w, dtype), jnp.zeros(w, bool), slots), k=jnp.zeros(w, i32),
        r=jnp.full(w, m, i32), fin=jnp.zeros((w, 5), dtype), iin=jnp.zeros((w, 2), i32),
        head=i32(0), out_f=jnp.zeros((m, 3), dtype), out_i=jnp.zeros((m, 7), i32),
    )  # fmt: skip
    c = jax.lax.while_loop(lambda c: (c.head < m) | jnp.any(c.r < m), body, c)
    s_cos, s_sin, x_end = c.out_f[:, 0], c.out_f[:, 1], c.out_f[:, 2]
    cycles, undefined, on1, on2, chatter, prot_end, settled = c.out_i.T
    phase, resultant = simulate.circular_summary(s_cos, s_sin, cycles)
    out = ExactResult(
        phase=phase[:, None], resultant=resultant[:, None], cycles=cycles[:, None],
        undefined=undefined[:, None], onsets=jnp.stack([on1, on2], axis=-1), chatter=chatter,
        x=jnp.stack([jnp.full_like(x_end, p.ipep), x_end], axis=-1),
        prot=jnp.stack([jnp.ones(m, bool), prot_end > 0], axis=-1),
    )  # fmt: skip
    return out, settled


def _levels(n: int) -> list[int]:
    """Compacted batch sizes of ``_cascade``, largest first (an eighth of the last each,
    at least ``MIN_LANES``)."""
    out, m = [], n // 8
    while m >= MIN_LANES:
        out.append(m)
        m //= 8
    return out


def _loop(x, prot, p: ExactParams, k_lo, k_hi, n_cycles: int, max_period: int, compact=False,
          lanes: int = 0):  # fmt: skip
    """``run_batch`` plus ``settled`` ((runs,) int32: the cycle at which the shortcut took
    over, -1 if none). Written over the whole batch (leading run axis), not vmapped: each
    cycle runs the event loop only on the runs that still need it (not yet periodic, window
    not over), compacted into a smaller batch when they are few, and skips it when there are
    none; the loop ends after the batch's last window cycle, and ``_fill`` adds the periodic
    rest of each frozen run's window in closed form."""
    if lanes:
        return _queue(x, prot, p, k_lo, k_hi, n_cycles, max_period, min(lanes, x.shape[0]))
    dtype = x.dtype
    g = jax.vmap(lambda q: _segments(q, dtype))(p)
    n_runs = x.shape[0]
    ln = _fresh(x, prot, max(max_period, 1))
    n = jnp.minimum(jnp.max(k_hi, initial=-1) + 1, n_cycles)
    # Each compacted size is another copy of the event loop to compile (seconds each), so
    # only grids large enough to repay it compact (``run_chunks``).
    sizes = tuple(_levels(n_runs)) if compact else ()
    _, ln = _cascade(jnp.int32(0), ln, p, g, k_lo, k_hi, n, sizes, max_period)
    if max_period:
        ln = _fill(ln, k_lo, k_hi, max_period)
    s_cos, s_sin, cycles, undefined, on1, on2, chatter = ln.acc
    x, prot = ln.x, ln.prot
    phase, resultant = simulate.circular_summary(s_cos, s_sin, cycles)
    out = ExactResult(
        phase=phase[:, None], resultant=resultant[:, None], cycles=cycles[:, None],
        undefined=undefined[:, None], onsets=jnp.stack([on1, on2], axis=-1), chatter=chatter,
        x=jnp.stack([jnp.full_like(x, p.ipep), x], axis=-1),
        prot=jnp.stack([jnp.ones_like(prot), prot], axis=-1),
    )  # fmt: skip
    return out, ln.settled


def run_one(
    x, prot, p: ExactParams, k_lo, k_hi, *, n_cycles: int, max_period: int = MAX_PERIOD
) -> ExactResult:
    """Propagate one run over ``n_cycles`` cycles of L1 and reduce it to statistics.

    x, prot: () L2's initial state at t = 0 (L1 at IPEP, protracting).
    k_lo, k_hi: () int32, first and last window cycle of this run (``window_cycles``);
        cycles after ``k_hi`` are skipped, so the final state is at ``(k_hi + 1) T1``.
    n_cycles: static cycle count, at least ``k_hi + 1`` for every run of a batch.
    max_period: static, the periodic-orbit shortcut (``docs/exact.md``): once L2's state at a
        cycle start equals, bit for bit, its state 1..``max_period`` cycles earlier, the
        float loop is periodic, and the cycles that follow are replayed from the stored
        period instead of running the event loop (bit for bit what the event loop gives);
        an uncoupled cycle ends in its exact start state (``_events``). 0 turns both off.
    """
    one = jax.tree_util.tree_map(lambda a: jnp.asarray(a)[None], (x, prot, p, k_lo, k_hi))
    out = run_batch(*one, n_cycles=n_cycles, max_period=max_period)
    return jax.tree_util.tree_map(lambda a: a[0], out)


def run_batch(
    x,
    prot,
    p: ExactParams,
    k_lo,
    k_hi,
    *,
    n_cycles: int,
    max_period: int = MAX_PERIOD,
    compact: bool = False,
    lanes: int = 0,
) -> ExactResult:
    """``run_one`` over a leading run axis of every array leaf; ``compact``: lane compaction
    (``_cascade``). Not jitted: see ``compiled_batch``."""
    return _loop(x, prot, p, k_lo, k_hi, n_cycles, max_period, compact, lanes)[0]


def settled_batch(x, prot, p: ExactParams, k_lo, k_hi, *, n_cycles: int,
                  max_period: int = MAX_PERIOD, compact: bool = False, lanes: int = 0
                  ) -> tuple[ExactResult, jax.Array]:  # fmt: skip
    """``run_batch`` and, per run, the first cycle that the shortcut replayed instead of
    running the event loop ((runs,) int32, -1: none up to ``k_hi``). A diagnostic for
    benchmarks and tests; not jitted."""
    return _loop(x, prot, p, k_lo, k_hi, n_cycles, max_period, compact, lanes)


_CACHE: dict = {}


def compiled_batch(n_cycles: int, max_period: int = MAX_PERIOD, compact: bool = False,
                   lanes: int = 0):  # fmt: skip
    """A jitted ``run_batch`` sharded over the local devices along the run axis (as the Euler
    engine's), cached per setting (static parameters retrace through the pytree)."""
    key = (n_cycles, max_period, compact, lanes)
    if key not in _CACHE:
        fn = lambda *a: run_batch(*a, n_cycles=n_cycles, max_period=max_period,  # noqa: E731
                                  compact=compact, lanes=lanes)  # fmt: skip
        _CACHE[key] = simulate.sharded_jit(fn, independent=True)
    return _CACHE[key]


def window_cycles(t1: np.ndarray, transient: float, window: float) -> tuple[np.ndarray, ...]:
    """First and last window cycle ``(k_lo, k_hi)`` of runs with periods ``t1`` (float64).

    Cycle k is in the window iff ``k >= 1``, ``k T1 >= transient`` and
    ``(k + 1) T1 < transient + window`` (``docs/exact-spec.md``); the inequalities are
    decided in float64 whatever the engine's dtype. ``k_hi < k_lo`` when there is none.
    Returns int32 arrays shaped like ``t1``.
    """
    t1 = np.asarray(t1, np.float64)
    end = transient + window
    lo = np.ceil(transient / t1)
    # The quotient can round across an integer; settle on the product test itself.
    lo = np.where((lo - 1) * t1 >= transient, lo - 1, lo)
    lo = np.where(lo * t1 < transient, lo + 1, lo)
    lo = np.maximum(lo, 1)
    hi = np.floor(end / t1) - 1
    hi = np.where((hi + 1) * t1 >= end, hi - 1, hi)
    hi = np.where((hi + 2) * t1 < end, hi + 1, hi)
    return lo.astype(np.int32), hi.astype(np.int32)


def pair_rows(cfg) -> tuple[simulate.Rows, tuple[int, ...], int]:
    """The runs of a pair sweep for the exact engine, as ``(Rows of (x, prot, params, k_lo,
    k_hi), grid_shape, n_cycles)`` in the Euler grid's C order over ``(start, alpha, vbar,
    ic)`` (``simulate.pair_rows``: the same L2 starts, and its couplings ``alpha[:, k, 0, 1]``
    as ``a``); the static cycle count comes from the shortest period, so it is the whole
    grid's. Each chunk's rows are built from the grid axes directly (per-speed quantities once
    per speed), not through the Euler grid's per-run coupling tensors."""
    dtype = np.dtype(cfg.dtype)
    _, shape = simulate.pair_rows(cfg)
    prot_of = np.array([s == "protraction" for s in cfg.starts])
    alpha_v, vbar_v, x0_v = (np.asarray(v, np.float64) for v in (cfg.alpha, cfg.vbar, cfg.x0))
    k_lo_v, k_hi_v = window_cycles(period(vbar_v, cfg.vp, cfg.iaep, cfg.ipep), cfg.transient,
                                   cfg.window)  # fmt: skip
    ur_v = (vbar_v * cfg.vp).astype(dtype)

    def build(lo: int, hi: int):
        i_s, i_a, i_v, i_x = np.unravel_index(np.arange(lo, hi, dtype=np.int64), shape)
        a = np.zeros((hi - lo, 3), dtype)
        a[:, cfg.mechanism - 1] = alpha_v[i_a]
        params = ExactParams(
            ur=ur_v[i_v], a=a, vp=cfg.vp, iaep=cfg.iaep, ipep=cfg.ipep, c=cfg.c,
            max_events=cfg.max_events,
        )  # fmt: skip
        return (x0_v[i_x].astype(dtype), prot_of[i_s], params, k_lo_v[i_v], k_hi_v[i_v])

    return simulate.Rows(math.prod(shape), build), shape, max(int(k_hi_v.max()) + 1, 0)


def pair_grid(cfg) -> tuple[tuple, tuple[int, ...], int]:
    """Flat runs of a pair sweep for the exact engine, all at once (``pair_rows``).

    Returns ``((x, prot, params, k_lo, k_hi), grid_shape, n_cycles)``: L2's initial state
    (runs,), ``ExactParams`` with (runs,) / (runs, 3) leaves, the window cycles (runs,) and the
    static cycle count (the largest ``k_hi + 1``, from the shortest period).
    """
    r, shape, n_cycles = pair_rows(cfg)
    return r(0, r.n), shape, n_cycles


def run_chunks(
    args: tuple,
    n_cycles: int,
    *,
    chunk_size: int,
    progress: Callable | None = None,
    max_period: int = MAX_PERIOD,
    **kw,
) -> dict[str, np.ndarray]:
    """Run every row of ``args`` (from ``pair_grid``) in chunks of at most ``chunk_size``
    runs, sharded over the local devices (``simulate.map_chunks``; ``kw``: its ``store`` and
    ``executor``). ``progress(done_runs, total_runs)`` is called after each chunk;
    ``max_period``: the periodic-orbit shortcut (``run_one``; 0 = off, same results). Each
    device feeds its runs through a queue of ``LANES`` lanes (``_queue``): one compiled
    shape, whatever the grid. Returns the ``ExactResult`` fields as numpy arrays with a
    leading run axis."""
    args_k = (n_cycles, max_period, False, LANES)
    fn = simulate.Kernel("legjax.engine.exact", "compiled_batch", args_k)
    return simulate.map_chunks(fn, args, chunk_size=chunk_size, progress=progress, **kw)


def run_sweep_results(cfg, progress: Callable | None = None, **kw):
    """Every run of the pair sweep ``cfg``: ``(results, grid_shape)`` for ``io.make_cube``."""
    grid, shape, n_cycles = pair_rows(cfg)
    return run_chunks(grid, n_cycles, chunk_size=cfg.chunk_size, progress=progress, **kw), shape
