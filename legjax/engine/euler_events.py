"""Euler for pairs from event to event: the same float trajectory as ``model.step`` step by
step (``docs/euler-spec.md``), bit for bit, without computing most of its steps.

Why it can be exact (``docs/numerics.md``, "Event-to-event Euler"). Between switches a leg
moves by one float increment ``h`` per step, ``x_{j+1} = fl(x_j + h)``. While ``x_j`` and the
exact ``x_j + h`` lie in the binade of ``x`` (magnitudes in ``[2^e, 2^(e+1))``, ulp ``u``),
``x_j`` is a multiple of ``u`` and rounding to nearest gives ``fl(x_j + h) = x_j + d`` with one
constant ``d`` (a multiple of ``u``): ``d = round_u(h)``, except at a tie (``h / u = m + 1/2``)
where ties-to-even makes the increment depend on the parity of ``x_j / u``; after one step
``x / u`` is even and stays even, the increment is then the even one of ``m, m + 1``. So the
two increments ``d = fl(x + h) - x`` and ``d2`` of the next step are computed in floats; when
they are equal the increment is constant until the leg leaves the binade, else only one step
is taken in closed form. Then ``x_{j} = x + j d`` exactly (every term is a multiple of ``u``
below ``2^(e+1)``), and the threshold tests are monotone in j, so the first step at which a
leg meets its threshold or leaves its binade is a floor or ceil of one quotient; the float
quotient is lowered by a bound on its rounding error (``_below``), so a jump is never too
long (at worst one step short, and the next iteration takes that step).

One iteration of the loop (vectorised over the runs of a batch) jumps every leg of a run over
the ``k`` steps in which nothing happens to any of them (no switch, no change of the sender's
mechanism output, every leg inside its binade), then takes one real ``model.step`` (switches,
onsets, statistics). A leg crosses about 15 binades per half-cycle (-1 to 1, most of them
near 0, a few steps each), and the two legs' crossings interleave, so a Fig. 4B run takes
about 64 iterations per cycle (4 of them switches) instead of 400-2200 steps: 1,650 on
average and 2,420 at vbar = 1 for 15,000 steps. An iteration costs about 100 vector
operations and, on XLA:CPU, one pass over the batch per carried array; measured, it costs
20-35 ns per run against 1-3 ns for a scan step, so on the 2-core CPU this path is no
faster than the scan at dt 0.01; at smaller dt the scan's steps grow and these iterations
barely do (3.9x at dt 0.001), so sweeps choose it there (``simulate.events_pay``;
``simulate.run_batch(events=True)`` selects it by hand; docs/performance.md).

Applies to pairs with the sender (leg 0, the reference) uncoupled and one M1 or M2 coupling
0 -> 1 (``applies``). M3's PEP changes at every step of the sender's retraction, so M3 and
networks keep the step-by-step scan (``simulate.run_one``).

Statistics are those of ``simulate.run_one`` (``docs/euler-spec.md``), updated at the real
steps. cos and sin of a closed cycle's phase are not computed per iteration: the phase waits
in ``pend`` and every ``FLUSH`` iterations all pending phases enter the sums (a run whose
sender is about to close a second cycle while one is pending waits for the flush).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

from legjax.engine.model import LegState, StepParams, has_aep_channel, step

FLUSH = 16  # iterations between evaluations of cos / sin of the pending phases
_CAP = float(2**20)  # largest jump considered (float quotients are exact to far below 1 here)


def applies(state: LegState, p: StepParams, ref: int) -> bool:
    """Whether ``run_pair`` computes this batch: a pair, reference leg 0, one M1 or M2 entry
    0 -> 1 (static properties of ``p``), no duration timer and no AEP channel."""
    return (
        state.x.shape[0] == 2
        and ref == 0
        and state.t is None
        and not p.durations
        and not has_aep_channel(p)
        and p.pattern in (((0, 0, 1),), ((1, 0, 1),))
    )


class _Acc(NamedTuple):
    """Per-run running statistics, batch shape B (legs first where (2, *B)).

    n: step index of the next real step (all steps before it are done).
    n1: window step of the last reference onset, -1 before the first.
    cnt, first: window onsets of leg 1 in the open cycle (saturating at 2), the first's step.
    s_cos, s_sin, cycles, undefined: the sums over closed cycles.
    onsets, last: (2, *B) window onsets per leg and the step of the last one, -1 if none.
    chatter: window onsets with PEP above IAEP.
    pend, phi: a closed defined cycle whose cos / sin are not yet in the sums, its phase.
    """

    n: jax.Array
    n1: jax.Array
    cnt: jax.Array
    first: jax.Array
    s_cos: jax.Array
    s_sin: jax.Array
    cycles: jax.Array
    undefined: jax.Array
    onsets: jax.Array
    last: jax.Array
    chatter: jax.Array
    pend: jax.Array
    phi: jax.Array


def _binade(x):
    """Lower and upper edges ``(2^e + u, 2^(e+1) - u)`` of the magnitudes of x's binade,
    inset by one ulp ``u`` (``x`` normal; for 0 both edges are 0 or tiny, no jump follows)."""
    ints = jnp.int64 if x.dtype == jnp.float64 else jnp.int32
    nmant = jnp.finfo(x.dtype).nmant
    mask = jnp.asarray(0x7FF << 52 if x.dtype == jnp.float64 else 0xFF << 23, ints)
    bits = jax.lax.bitcast_convert_type(jnp.abs(x), ints) & mask
    p2 = jax.lax.bitcast_convert_type(bits, x.dtype)  # 2^e, exactly
    p2 = jnp.where(p2 > 0, p2, jnp.nan)  # 0 or subnormal: NaN edges, so no jump
    u = p2 * (2.0**-nmant)
    return p2 + u, (p2 + p2) - u


def _below(q, eps):
    """floor(q - eps) clipped to [0, _CAP] (NaN -> 0), as a float: a count that is never
    above floor of the exact quotient when |q - exact| <= eps."""
    f = jnp.floor(q - eps)
    return jnp.where(f >= 0, jnp.minimum(f, _CAP), 0.0)


def _m2(x, prot, p: StepParams):
    """Eq. 3 (clock-free M2) of a leg as a bool, the model's own comparisons."""
    return ~prot & ((1.0 - p.c) * p.iaep <= x) & (x <= p.iaep)


def _jump(x, prot, p: StepParams, n_left):
    """Steps ``k`` (float, (B,)) over which nothing happens to either leg, and the
    increments ``d`` ((2, B)): ``x + j d`` for j <= k are the next positions, exactly.

    Every count is a floor or ceil of a float quotient ``q`` lowered by a bound on its error
    (``eps``: three roundings of at most 2^-p relative each, p the mantissa width), so it never
    exceeds the exact count: a jump is never too long, at worst one step short.
    """
    h = jnp.where(prot, p.dxp, p.dxr)
    y1 = x + h
    d = y1 - x
    d2 = (y1 + h) - y1
    lo, hi = _binade(x)
    away = (x > 0) == (d > 0)  # moving away from 0: the binade's upper edge bounds it
    edge = jnp.where(x > 0, 1.0, -1.0) * jnp.where(away, hi, lo)
    r = 1.0 / d
    rel = 2.0 ** (2 - jnp.finfo(x.dtype).nmant)  # 8 * 2^-(nmant + 1) > 3 roundings
    q = (edge - x) * r
    # Ties: the increment settles after one step (module docstring), so only then jump more.
    k = jnp.where(
        d == d2, _below(q, rel * jnp.abs(q)), jnp.minimum(_below(q, rel * jnp.abs(q)), 1.0)
    )
    thr = jnp.where(prot, p.iaep, _pep(x, prot, p))  # x >= iaep (prot), x <= pep (retracting)
    q = (thr - x) * r
    k = jnp.minimum(k, _ceil_below(q, rel * jnp.abs(q)))  # steps before the first switch
    k = jnp.minimum(k[0], k[1])
    if p.pattern[0][0] == 1:  # M2: the sender's output flips at x <= iaep and at x < lo2
        lo2 = (1.0 - p.c) * p.iaep
        q1 = (p.iaep - x[0]) * r[0]
        q2 = (lo2 - x[0]) * r[0]
        t2 = jnp.where(x[0] > p.iaep, _ceil_below(q1, rel * jnp.abs(q1)),
                       _below(q2, rel * jnp.abs(q2)) + 1.0)  # fmt: skip
        k = jnp.minimum(k, jnp.where(prot[0] | (x[0] < lo2), _CAP, t2))
    return jnp.minimum(k, n_left.astype(x.dtype)), d


def _ceil_below(q, eps):
    """ceil(q - eps) clipped to [0, _CAP] (NaN -> 0): never above ceil of the exact q."""
    f = jnp.ceil(q - eps)
    return jnp.where(f >= 0, jnp.minimum(f, _CAP), 0.0)


def _pep(x, prot, p: StepParams):
    """(2, B) PEPs as ``model.pep`` forms them: IPEP for leg 0, eq. 5 for leg 1."""
    k = p.pattern[0][0]
    m = prot[0].astype(x.dtype) if k == 0 else _m2(x[0], prot[0], p).astype(x.dtype)
    return jnp.stack([jnp.full_like(x[0], p.ipep), p.ipep + p.alpha[k, 0, 1] * m])


def _record(acc: _Acc, onset, peps, active, p: StepParams, n_transient: int) -> _Acc:
    """The statistics of one real step at ``acc.n`` (``docs/euler-spec.md``): a reference
    onset closes the open cycle (its phase pending if defined), then leg 1's onset joins the
    new one; onsets before ``n_transient`` count for nothing."""
    n = acc.n - n_transient  # window step, as simulate counts them
    on = onset & active & (n >= 0)
    dtype = acc.s_cos.dtype
    close = on[0] & (acc.n1 >= 0)
    ok = close & (acc.cnt == 1)
    phi = (acc.first - acc.n1).astype(dtype) / jnp.maximum(n - acc.n1, 1).astype(dtype)
    cnt = jnp.where(on[0], 0, acc.cnt)
    return acc._replace(
        n1=jnp.where(on[0], n, acc.n1),
        cnt=jnp.where(on[1], jnp.minimum(cnt + 1, 2), cnt),
        first=jnp.where(on[1] & (cnt == 0), n, acc.first),
        cycles=acc.cycles + ok.astype(jnp.int32),
        undefined=acc.undefined + (close & ~ok).astype(jnp.int32),
        onsets=acc.onsets + on.astype(jnp.int32),
        last=jnp.where(on, n, acc.last),
        chatter=acc.chatter + (on[1] & (peps[1] > p.iaep)).astype(jnp.int32),
        pend=acc.pend | ok,
        phi=jnp.where(ok, phi, acc.phi),
    )


def _flush(acc: _Acc) -> _Acc:
    ang = (2 * math.pi) * acc.phi
    return acc._replace(
        s_cos=acc.s_cos + jnp.where(acc.pend, jnp.cos(ang), 0),
        s_sin=acc.s_sin + jnp.where(acc.pend, jnp.sin(ang), 0),
        pend=jnp.zeros_like(acc.pend),
    )


def _materialise(tree, always):
    """``tree``, computed once into buffers. XLA:CPU fuses cheap elementwise producers into
    every consumer (and drops optimization barriers), so each of the ~15 carried arrays would
    recompute the whole jump; the outputs of a conditional are materialised. ``always`` is a
    traced True."""
    never = lambda t: jax.tree_util.tree_map(jnp.zeros_like, t)  # noqa: E731
    return jax.lax.cond(always, lambda t: t, never, tree)


def _iterate(carry, p: StepParams, n_total: int, n_transient: int):
    """One jump and one real step of every run that is not done."""
    x, prot, acc = carry
    k, d = _jump(x, prot, p, n_total - acc.n)
    # Materialise the jump once: XLA:CPU would otherwise recompute it inside the fusion of
    # every carried array that depends on it (about 15 of them, 10x the cost).
    x, n = _materialise((x + k * d, acc.n + k.astype(jnp.int32)), acc.n[0] >= -1)
    s, onset, peps = step(LegState(x, prot), p)
    # A run with a pending phase whose sender is about to close a cycle waits for the flush.
    active = (n < n_total) & ~(acc.pend & onset[0])
    s, onset, peps, active = _materialise((s, onset, peps, active), acc.n[0] >= -1)
    acc = _record(acc._replace(n=n), onset, peps, active, p, n_transient)
    x = jnp.where(active, s.x, x)
    prot = jnp.where(active, s.prot, prot)
    return x, prot, acc._replace(n=n + active.astype(jnp.int32))


def _loop(x, prot, p: StepParams, n_transient: int, n_window: int):
    """The event loop over one group of runs: x, prot (2, G); p leaves (G,), (K, 2, 2, G)."""
    batch = x.shape[1:]
    zi = jnp.zeros(batch, jnp.int32)
    zf = jnp.zeros(batch, x.dtype)
    acc = _Acc(
        n=zi, n1=zi - 1, cnt=zi, first=zi, s_cos=zf, s_sin=zf, cycles=zi, undefined=zi,
        onsets=jnp.zeros((2, *batch), jnp.int32), last=jnp.full((2, *batch), -1, jnp.int32),
        chatter=zi, pend=jnp.zeros(batch, bool), phi=zf,
    )  # fmt: skip
    n_total = n_transient + n_window

    def cond(c):
        return jnp.any(c[2].n < n_total)

    def body(c):
        c = jax.lax.fori_loop(0, FLUSH, lambda _, c: _iterate(c, p, n_total, n_transient), c)
        return c[0], c[1], _flush(c[2])

    return jax.lax.while_loop(cond, body, (x, prot, acc))


def run_pair(state: LegState, p: StepParams, *, n_transient: int, n_window: int):
    """``simulate.run_one`` for a pair that ``applies``: ``(x, prot, _Acc)`` of every run,
    from event to event. state: x, prot (2, B); p: leaves (B,) and alpha (K, 2, 2, B).

    The loop runs as long as the batch's slowest run needs (the fastest speeds: most cycles).
    Sorting the runs by speed into 2-5 groups run one after the other (``lax.map``) was
    tried and made no difference beyond the machine's noise (docs/performance.md)."""
    return _loop(state.x, state.prot, p, n_transient, n_window)
