"""Euler integration of many runs: a jit-compiled ``lax.scan`` of ``model.step``, batched over
runs (legs-first: each leg's row contiguous over the runs, ``run_one``), with the phase
statistics streamed inside the scan (no trajectory is stored, so memory does not grow with the
number of steps).

Streaming reducer (``docs/euler-spec.md``). The per-step cost of the statistics is a shift and
two ORs on one 64-bit word per leg: bits 0..31 of ``hist`` hold the leg's protraction flag
after each step of the current block (bit 0 the newest), bits 32..62 flag the steps at which the
leg switched to protraction with its PEP above its AEP (chatter). The flag itself is bit 0, so the
word *is* the discrete half of the state and the scan carries nothing else per step.
Every ``BLOCK`` = 31 steps the words are decoded with popcount / count-leading-zeros into onset
step indices, cycles are closed and their phases accumulated (one division, cos and sin per block,
not per step), and the words restart from the current flag.

The transient is integrated without any bookkeeping: a cycle counts only if it starts at or
after the end of the transient, so nothing from the transient is needed.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
import math
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from legjax.engine import euler_events
from legjax.engine.backend import float64
from legjax.engine.model import (
    LegState,
    StepParams,
    aep,
    has_aep_channel,
    initial_timer,
    step,
)
from legjax.engine.progcache import CachedJit

BLOCK = 31  # steps per decoded word: protraction history needs BLOCK + 1 bits, chatter BLOCK
_CHAT = 32  # bit offset of the chatter history inside the word


class PhaseAcc(NamedTuple):
    """Running statistics of one run between blocks; ``P`` phased legs, ``L`` legs.

    n1: () int32, window step of the last reference onset, -1 before the first.
    count: (P,) int32, onsets of each phased leg in the current cycle (saturates at 2).
    first: (P,) int32, window step of that leg's first onset in the current cycle.
    s_cos, s_sin: (P,) float, sums of cos(2 pi phi), sin(2 pi phi) over defined cycles.
    cycles, undefined: (P,) int32, counts of defined / undefined cycles.
    onsets: (L,) int32, protraction onsets of every leg in the window.
    last: (L,) int32, window step of every leg's last onset, -1 when none.
    chatter: () int32, onsets (any leg) with PEP above AEP, in the window.
    overflow: () int32, reference cycles lost because two closed within one block (possible
        only when the reference leg is itself coupled and chatters).
    """

    n1: jax.Array
    count: jax.Array
    first: jax.Array
    s_cos: jax.Array
    s_sin: jax.Array
    cycles: jax.Array
    undefined: jax.Array
    onsets: jax.Array
    last: jax.Array
    chatter: jax.Array
    overflow: jax.Array


class RunResult(NamedTuple):
    """Per-run results (batched: leading ``runs`` axis).

    phase: (P,) float in [0, 1), circular mean phase, NaN when no cycle was defined.
    resultant: (P,) float, mean resultant length, NaN when no cycle was defined.
    cycles, undefined: (P,) int32.
    onsets: (L,) int32, protraction onsets per leg in the window.
    last_onset: (L,) int32, step index (from t = 0) of each leg's last onset, -1 when none.
    chatter, overflow: () int32.
    x, prot: (L,) final state.
    """

    phase: jax.Array
    resultant: jax.Array
    cycles: jax.Array
    undefined: jax.Array
    onsets: jax.Array
    last_onset: jax.Array
    chatter: jax.Array
    overflow: jax.Array
    x: jax.Array
    prot: jax.Array


def _init_acc(legs: int, n_phased: int, dtype, batch: tuple[int, ...] = ()) -> PhaseAcc:
    zi = jnp.zeros((n_phased, *batch), jnp.int32)
    zf = jnp.zeros((n_phased, *batch), dtype)
    return PhaseAcc(
        n1=jnp.full(batch, -1, jnp.int32),
        count=zi,
        first=zi,
        s_cos=zf,
        s_sin=zf,
        cycles=zi,
        undefined=zi,
        onsets=jnp.zeros((legs, *batch), jnp.int32),
        last=jnp.full((legs, *batch), -1, jnp.int32),
        chatter=jnp.zeros(batch, jnp.int32),
        overflow=jnp.zeros(batch, jnp.int32),
    )


def _u64(v) -> jax.Array:
    return jnp.asarray(v, jnp.uint64)


def _popcount(w) -> jax.Array:
    return jax.lax.population_count(w).astype(jnp.int32)


def _earliest(w, nbits: int) -> jax.Array:
    """Block step of the earliest onset in word ``w`` (bit k <-> step nbits - 1 - k)."""
    return (nbits - 1 - (63 - jax.lax.clz(w).astype(jnp.int32))).astype(jnp.int32)


def _latest(w, nbits: int) -> jax.Array:
    """Block step of the latest onset in ``w`` (lowest set bit)."""
    tz = _popcount((w & (~w + _u64(1))) - _u64(1))
    return (nbits - 1 - tz).astype(jnp.int32)


def _decode(acc: PhaseAcc, hist, base, nbits: int, ref: int, phased) -> PhaseAcc:
    """Decode one block of ``nbits`` steps starting at window step ``base``.

    hist: (L,) uint64 words as described in the module docstring.
    """
    low = _u64((1 << nbits) - 1)
    onset = (~hist >> _u64(1)) & hist & low
    chat = (hist >> _u64(_CHAT)) & low
    any_on = onset != 0
    acc = acc._replace(
        onsets=acc.onsets + _popcount(onset),
        last=jnp.where(any_on, base + _latest(onset, nbits), acc.last),
        chatter=acc.chatter + jnp.sum(_popcount(chat), axis=0, dtype=jnp.int32),
    )

    o_ref = onset[ref]
    has_ref = o_ref != 0
    t_first = _earliest(o_ref, nbits)  # the onset that closes the current cycle
    t_last = _latest(o_ref, nbits)  # the onset that opens the next one
    lost = jnp.maximum(_popcount(o_ref) - 1, 0)

    o_ph = onset[phased,]
    # Bits of steps strictly before t_first are the bits above k = nbits - 1 - t_first.
    k_first = _u64(nbits - 1 - t_first)
    k_last = _u64(nbits - 1 - t_last)
    before = jnp.where(has_ref, o_ph & ~((_u64(2) << k_first) - _u64(1)), o_ph)
    after = o_ph & ((_u64(2) << k_last) - _u64(1))
    n_before = _popcount(before)
    total = jnp.minimum(acc.count + n_before, 2)
    first = jnp.where(acc.count > 0, acc.first, base + _earliest(before, nbits))

    close = has_ref & (acc.n1 >= 0)
    ok = close & (total == 1)
    dtype = acc.s_cos.dtype
    n_ref = base + t_first
    phi = (first - acc.n1).astype(dtype) / jnp.maximum(n_ref - acc.n1, 1).astype(dtype)
    ang = (2 * math.pi) * phi
    return acc._replace(
        s_cos=acc.s_cos + jnp.where(ok, jnp.cos(ang), 0),
        s_sin=acc.s_sin + jnp.where(ok, jnp.sin(ang), 0),
        cycles=acc.cycles + ok.astype(jnp.int32),
        undefined=acc.undefined + (close & ~ok).astype(jnp.int32),
        n1=jnp.where(has_ref, base + t_last, acc.n1),
        count=jnp.where(has_ref, jnp.minimum(_popcount(after), 2), total),
        first=jnp.where(has_ref, base + _earliest(after, nbits), first),
        overflow=acc.overflow + lost,
    )


def circular_summary(s_cos, s_sin, cycles) -> tuple[jax.Array, jax.Array]:
    """Circular mean phase in [0, 1) and mean resultant length from the sums of
    ``cos(2 pi phi)``, ``sin(2 pi phi)`` over ``cycles`` defined cycles (any equal shapes);
    both NaN where ``cycles == 0`` (``docs/euler-spec.md``)."""
    none = cycles == 0
    phase = jnp.mod(jnp.arctan2(s_sin, s_cos) / (2 * math.pi), 1.0)
    # mod can round a tiny negative angle up to exactly 1.0; phases live in [0, 1).
    phase = jnp.where(phase >= 1.0, 0.0, phase)
    resultant = jnp.hypot(s_cos, s_sin) / jnp.maximum(cycles, 1).astype(s_cos.dtype)
    return jnp.where(none, jnp.nan, phase), jnp.where(none, jnp.nan, resultant)


def run_one(
    state: LegState,
    p: StepParams,
    *,
    n_transient: int,
    n_window: int,
    ref: int = 0,
    unroll: int = 1,
) -> RunResult:
    """Integrate one run, or a batch of runs, for ``n_transient + n_window`` steps and reduce
    it to statistics.

    state: initial ``LegState`` with x (L, *B), prot (L, *B): legs first, any batch axes B
        trailing (empty for one run). Legs-first keeps each leg's row contiguous over runs,
        which vectorises the step ~4x better on CPU than a vmapped (runs, L) layout.
    p: ``StepParams`` with leaves of shape B (dxp, dxr) and (K, L, L, *B) (alpha).
    n_transient, n_window: static step counts; a reference cycle is counted only when it
        starts at a step >= n_transient and closes before the end (``docs/euler-spec.md``).
    ref: static index of the reference leg; every other leg is phased against it.
    unroll: static ``lax.scan`` unroll factor of the per-step loops.
    """
    legs, batch = state.x.shape[0], state.x.shape[1:]
    phased = tuple(i for i in range(legs) if i != ref)
    dtype = state.x.dtype
    receivers = sorted({i for _, _, i in p.pattern})
    can_chatter = jnp.asarray([i in receivers for i in range(legs)]).reshape(
        (legs,) + (1,) * len(batch)
    )

    def dyn(s, _):
        return step(s, p)[0], None

    state, _ = jax.lax.scan(dyn, state, None, length=n_transient, unroll=unroll)

    def inner(carry, _):
        x, t, hist = carry
        s0 = LegState(x, (hist & _u64(1)) == 1, t)
        s, onset, peps = step(s0, p)
        aeps = aep(s0, p) if has_aep_channel(p) else p.iaep  # CSE'd with the step's own
        chat = onset & can_chatter & (peps > aeps)
        hist = (hist << _u64(1)) | s.prot.astype(jnp.uint64)
        hist = hist | (chat.astype(jnp.uint64) << _u64(_CHAT))
        # The move again (the step's own addition, bit for bit), but from the new word: the
        # word's fusion then runs first and x's after it, x's reading no old word, so XLA
        # updates x in place instead of copying x and the word every step (1.25x).
        x = x + jnp.where((hist & _u64(1)) == 1, p.dxp, p.dxr)
        return (x, s.t, hist), None

    def run_block(carry, nbits: int):
        x, t, prot, acc, base = carry
        (x, t, hist), _ = jax.lax.scan(
            inner, (x, t, prot.astype(jnp.uint64)), None, length=nbits, unroll=unroll
        )
        acc = _decode(acc, hist, base, nbits, ref, phased)
        return (x, t, (hist & _u64(1)) == 1, acc, base + nbits)

    carry = (state.x, state.t, state.prot, _init_acc(legs, len(phased), dtype, batch), jnp.int32(0))
    n_blocks, rest = divmod(n_window, BLOCK)
    carry, _ = jax.lax.scan(lambda c, _: (run_block(c, BLOCK), None), carry, None, length=n_blocks)
    if rest:
        carry = run_block(carry, rest)
    x, _, prot, acc, _ = carry

    phase, resultant = circular_summary(acc.s_cos, acc.s_sin, acc.cycles)
    return RunResult(
        phase=phase,
        resultant=resultant,
        cycles=acc.cycles,
        undefined=acc.undefined,
        onsets=acc.onsets,
        last_onset=jnp.where(acc.last >= 0, acc.last + n_transient, -1),
        chatter=acc.chatter,
        overflow=acc.overflow,
        x=x,
        prot=prot,
    )


def run_batch(
    state: LegState,
    p: StepParams,
    *,
    n_transient: int,
    n_window: int,
    ref: int = 0,
    unroll: int = 1,
    events: bool = False,
) -> RunResult:
    """``run_one`` over a leading run axis of every array leaf (the one batching boundary of
    the package): the run axis is moved last, so ``run_one`` works on contiguous per-leg rows,
    and moved back in the results. Not jitted: see ``compiled_batch``.

    events: run pairs that ``euler_events.applies`` to (M1 or M2 from the reference leg)
    from event to event (``run_events``: the same results, bit for bit). Its cost grows with
    the number of cycles, the scan's with the number of steps, so it pays only at small dt
    (``events_pay``, which sweeps use to choose; docs/performance.md)."""
    last = lambda a: None if a is None else jnp.moveaxis(a, 0, -1)  # noqa: E731
    state = LegState(last(state.x), last(state.prot), last(state.t))
    p = dataclasses.replace(p, alpha=last(p.alpha))
    if events and euler_events.applies(state, p, ref):
        res = run_events(state, p, n_transient=n_transient, n_window=n_window)
    else:
        res = run_one(state, p, n_transient=n_transient, n_window=n_window, ref=ref,
                      unroll=unroll)  # fmt: skip
    return jax.tree_util.tree_map(last, res)


# Event-to-event Euler pays above this mean number of steps per sender cycle (events_pay's
# formula). Measured (M1 pairs, 2,000 runs, 20 vbar in [0.1, 1], 2 loaded cores, scan /
# events wall): 0.62-0.67x at dt 0.01 (745 steps per cycle), 0.95x at 0.005 (1,490),
# 1.15-1.33x at 0.004 (1,862), 1.87x at 0.0025 (2,980), 2.1-2.4x at 0.002 (3,725) and 3.9x
# at 0.001 (7,449).
EVENTS_MIN_CYCLE_STEPS = 1700


def events_pay(cfg) -> bool:
    """Whether a pair sweep's Euler runs go from event to event (``run_batch(events=True)``,
    the same results bit for bit): the mean over ``cfg.vbar`` of the steps per uncoupled
    sender cycle, ``D / (v_p dt) (1 + 1 / vbar)``, is at least ``EVENTS_MIN_CYCLE_STEPS``.
    Pairs the event path does not apply to (M3, timers) keep the scan either way."""
    if cfg.network is not None:
        return False
    d = abs(cfg.iaep - cfg.ipep)
    steps = d / (cfg.vp * cfg.dt) * (1.0 + np.mean(1.0 / np.asarray(cfg.vbar, float)))
    return bool(steps >= EVENTS_MIN_CYCLE_STEPS)


def run_events(state: LegState, p: StepParams, *, n_transient: int, n_window: int) -> RunResult:
    """``run_one`` from event to event (``legjax.engine.euler_events``: the same trajectory,
    bit for bit), for a batch that ``euler_events.applies`` to; state (2, *B)."""
    x, prot, acc = euler_events.run_pair(state, p, n_transient=n_transient, n_window=n_window)
    phase, resultant = circular_summary(acc.s_cos, acc.s_sin, acc.cycles)
    return RunResult(
        phase=phase[None], resultant=resultant[None], cycles=acc.cycles[None],
        undefined=acc.undefined[None], onsets=acc.onsets,
        last_onset=jnp.where(acc.last >= 0, acc.last + n_transient, -1), chatter=acc.chatter,
        overflow=jnp.zeros_like(acc.chatter), x=x, prot=prot,
    )  # fmt: skip


_CACHE: dict = {}


def sharded_jit(fn, *, independent: bool = False):
    """``jax.jit(fn)`` with every argument and result sharded over all local devices along
    its leading (run) axis; a plain ``jax.jit`` on one device. Shared by the Euler and the
    exact engine (``legjax.engine.exact``). Its executables persist between processes
    (``progcache.CachedJit``).

    independent: run ``fn`` on each device's rows separately (``jax.shard_map``), for a
    ``fn`` whose runs do not interact. That matters for data-dependent loops: a vmapped
    ``lax.while_loop`` partitioned by XLA's SPMD pass tests its condition over all devices
    (a cross-device reduction every iteration), while under ``shard_map`` each device loops
    only as long as its own rows need.
    """
    devices = jax.local_devices()
    if len(devices) == 1:
        return CachedJit(jax.jit(fn))
    mesh = jax.sharding.Mesh(np.array(devices), ("runs",))
    spec = jax.sharding.PartitionSpec("runs")
    if independent:
        # check_vma=False: fn uses no collectives, and its loops start from constants (a
        # zero time, zero counts) that the replication checker would otherwise reject.
        mapped = jax.shard_map(fn, mesh=mesh, in_specs=spec, out_specs=spec, check_vma=False)
        return CachedJit(jax.jit(mapped))
    shard = jax.sharding.NamedSharding(mesh, spec)
    return CachedJit(jax.jit(fn, in_shardings=shard, out_shardings=shard))


def compiled_batch(
    n_transient: int, n_window: int, ref: int = 0, unroll: int = 1, events: bool = False
):
    """A jitted ``run_batch`` for the given static settings, sharded over all local devices
    along the run axis (a no-op on one device). ``events``: ``run_batch``'s event-to-event
    path (each device then runs its own event loop, ``sharded_jit``). Cached per setting."""
    key = (n_transient, n_window, ref, unroll, events)
    if key not in _CACHE:
        fn = lambda s, q: run_batch(  # noqa: E731
            s,
            q,
            n_transient=n_transient,
            n_window=n_window,
            ref=ref,
            unroll=unroll,
            events=events,
        )
        # The event loop is a while_loop: shard_map lets each device stop when its runs do.
        _CACHE[key] = sharded_jit(fn, independent=events)
    return _CACHE[key]


@dataclasses.dataclass(frozen=True)
class Rows:
    """Per-run inputs built on demand: ``build(lo, hi)`` returns the pytree of rows
    ``lo:hi`` of a grid of ``n`` runs, so a sweep never holds the inputs of the whole grid
    (``map_chunks`` builds each chunk's rows as it starts it)."""

    n: int
    build: Callable

    def __call__(self, lo: int, hi: int):
        return self.build(lo, hi)


def rows(args, lo: int, hi: int):
    """Rows ``lo:hi`` of ``args``: a ``Rows`` (built now) or pytrees of arrays (sliced)."""
    if isinstance(args, Rows):
        return args(lo, hi)
    return jax.tree_util.tree_map(lambda a: a[lo:hi], args)


def n_rows(args) -> int:
    """Length of the run axis of ``args`` (a ``Rows`` or pytrees of arrays)."""
    return args.n if isinstance(args, Rows) else jax.tree_util.tree_leaves(args)[0].shape[0]


def _grid_index(shape: tuple[int, ...], lo: int, hi: int) -> tuple[np.ndarray, ...]:
    """Grid indices of the flat runs ``lo:hi`` (C order over ``shape``)."""
    return np.unravel_index(np.arange(lo, hi, dtype=np.int64), shape)


def pair_rows(cfg) -> tuple[Rows, tuple[int, ...]]:
    """The runs of a pair sweep as ``(Rows of (state, params), grid_shape)``, flat in C order
    over ``(start, alpha, vbar, ic)``; ``pair_grid`` builds all of them."""
    dtype = np.dtype(cfg.dtype)
    shape = (len(cfg.starts), len(cfg.alpha), len(cfg.vbar), len(cfg.x0))
    prot_of = np.array([s == "protraction" for s in cfg.starts])
    alpha_v, vbar_v, x0_v = (np.asarray(v, np.float64) for v in (cfg.alpha, cfg.vbar, cfg.x0))

    def build(lo: int, hi: int) -> tuple[LegState, StepParams]:
        i_s, i_a, i_v, i_x = _grid_index(shape, lo, hi)
        runs = hi - lo
        x = np.stack([np.full(runs, cfg.ipep), x0_v[i_x]], axis=1).astype(dtype)
        prot = np.stack([np.ones(runs, bool), prot_of[i_s]], axis=1)
        a = np.zeros((runs, 3, 2, 2), dtype)
        a[:, cfg.mechanism - 1, 0, 1] = alpha_v[i_a]
        # v_r * dt as (-vbar * v_p) * dt, the order the numpy baseline uses too.
        dxr = ((-vbar_v[i_v] * cfg.vp) * cfg.dt).astype(dtype)
        dxp = np.full(runs, cfg.vp * cfg.dt, dtype)
        params = StepParams(
            dxp=dxp, dxr=dxr, alpha=a, iaep=cfg.iaep, ipep=cfg.ipep, c=cfg.c,
            pattern=((cfg.mechanism - 1, 0, 1),),
        )  # fmt: skip
        return LegState(x, prot), params

    return Rows(math.prod(shape), build), shape


def pair_grid(cfg) -> tuple[LegState, StepParams, tuple[int, ...]]:
    """Flat runs of a pair sweep, in C order over ``(start, alpha, vbar, ic)``.

    L1 (the sender, leg 0) starts at ``(IPEP, v_p)``; L2 at ``x0`` in the start's velocity.
    Returns numpy-backed ``(state, params, grid_shape)`` with a leading run axis of length
    ``prod(grid_shape)`` (all runs at once: for small grids; sweeps use ``pair_rows``).
    """
    r, shape = pair_rows(cfg)
    return (*r(0, r.n), shape)


def _network_pattern(cfg) -> tuple[tuple[int, int, int], ...]:
    """``coupling_pattern`` of the whole grid's tensors, one speed row at a time (the
    pattern is static: every chunk must compile to the same step)."""
    net, L = cfg.network, len(cfg.network.legs)
    nz = np.zeros((5, L, L), bool)
    scale = np.asarray(cfg.alpha, np.float64)
    for v in np.asarray(cfg.vbar, np.float64):
        t = net.tensor_rows(np.full(len(scale), v), scale).astype(np.dtype(cfg.dtype))
        nz |= np.any(t != 0, axis=0)
    return tuple((int(k), int(j), int(i)) for k, j, i in zip(*np.nonzero(nz), strict=False))


def network_rows(cfg) -> tuple[Rows, tuple[int, ...]]:
    """The runs of a network sweep as ``(Rows of (state, params), grid_shape)``, flat in C
    order over ``(alpha, vbar, ic)``; ``network_grid`` builds all of them."""
    net = cfg.network
    dtype = np.dtype(cfg.dtype)
    shape = (len(cfg.alpha), len(cfg.vbar), net.n_ic)
    alpha_v, vbar_v = np.asarray(cfg.alpha, np.float64), np.asarray(cfg.vbar, np.float64)
    durations = tuple((j, i, int(np.floor(d / cfg.dt + 1e-9))) for j, i, d in net.durations())
    pattern = _network_pattern(cfg)

    def build(lo: int, hi: int) -> tuple[LegState, StepParams]:
        i_a, i_v, i_x = _grid_index(shape, lo, hi)
        runs = hi - lo
        alpha = net.tensor_rows(vbar_v[i_v], alpha_v[i_a]).astype(dtype)
        dxr = ((-vbar_v[i_v] * cfg.vp) * cfg.dt).astype(dtype)
        dxp = np.full(runs, cfg.vp * cfg.dt, dtype)
        ics, inverse = np.unique(i_x, return_inverse=True)  # each state drawn once
        x0, prot0 = net.initial_states(cfg.ipep, cfg.iaep, ics)
        x, prot = x0[inverse].astype(dtype), prot0[inverse]
        params = StepParams(
            dxp=dxp, dxr=dxr, alpha=alpha, iaep=cfg.iaep, ipep=cfg.ipep, c=cfg.c,
            pattern=pattern, durations=durations,
        )  # fmt: skip
        return LegState(x, prot, initial_timer(x, prot, params)), params

    return Rows(math.prod(shape), build), shape


def network_grid(cfg) -> tuple[LegState, StepParams, tuple[int, ...]]:
    """Flat runs of a network sweep, in C order over ``(alpha, vbar, ic)``.

    ``alpha`` values scale the swept coupling groups (``legjax.network``); initial state
    ``ic`` is the same for every (alpha, vbar) (``Network.initial_states``). Returns
    numpy-backed ``(state, params, grid_shape)`` with a leading run axis (all runs at once:
    for small grids; sweeps use ``network_rows``).
    """
    r, shape = network_rows(cfg)
    return (*r(0, r.n), shape)


def _take(tree, lo: int, hi: int, size: int):
    """Rows lo:hi of ``tree`` (a ``Rows`` or pytrees of arrays), padded to ``size`` rows by
    repeating the last row (so every chunk has one static shape and compiles once)."""

    def pad(a):
        if hi - lo < size:
            extra = np.repeat(a[-1:], size - (hi - lo), axis=0)
            a = np.concatenate([a, extra], axis=0)
        return a

    return jax.tree_util.tree_map(pad, rows(tree, lo, hi))


@dataclasses.dataclass(frozen=True)
class Kernel:
    """A picklable handle on a compiled batch function, ``module.factory(*args)``, built once
    per process (so chunks can be shipped to other processes, ``legjax.cluster``)."""

    module: str
    factory: str
    args: tuple

    def __call__(self, *a):
        return _kernel_fn(self)(*a)


@functools.cache
def _kernel_fn(k: Kernel):
    return getattr(importlib.import_module(k.module), k.factory)(*k.args)


@float64  # every chunk, local or on a Dask worker thread, enters the x64 scope here
def run_chunk(fn, args: tuple, lo: int, hi: int, size: int) -> dict[str, np.ndarray]:
    """``fn`` on rows ``lo:hi`` of ``args`` padded to ``size`` rows; the result NamedTuple's
    fields as numpy arrays of ``hi - lo`` rows."""
    out = jax.device_get(fn(*_take(args, lo, hi, size)))
    return {f: np.asarray(getattr(out, f))[: hi - lo] for f in out._fields}


class Bounds:
    """Row bounds ``(lo, hi)`` of chunk ``k`` of ``runs`` rows in chunks of ``chunk_size``,
    computed on demand (a sequence: no list of every chunk's bounds is held)."""

    def __init__(self, runs: int, chunk_size: int):
        self.runs, self.chunk_size = int(runs), int(chunk_size)

    def __len__(self) -> int:
        return -(-self.runs // self.chunk_size)

    def __getitem__(self, k: int) -> tuple[int, int]:
        if not 0 <= k < len(self):
            raise IndexError(k)
        return k * self.chunk_size, min((k + 1) * self.chunk_size, self.runs)


def balanced_chunk(runs: int, chunk_size: int) -> int:
    """The smallest chunk that splits ``runs`` into as many chunks as ``chunk_size`` does.

    Every chunk is padded to one static size, so 20,000 runs in chunks of 16,384 would
    compute 32,768 lanes; two chunks of 10,000 compute the same runs with no padding. A
    store keeps its own chunk size (its files are numbered by it), so only chunks without
    one are balanced."""
    runs, chunk_size = max(int(runs), 1), max(int(chunk_size), 1)
    n_chunks = -(-runs // chunk_size)
    return -(-runs // n_chunks)


def map_chunks(
    fn, args, *, chunk_size: int, progress=None, store=None, executor=None, collect=True
) -> dict[str, np.ndarray] | None:
    """``fn(*args)`` over row chunks of at most ``chunk_size`` runs, results concatenated.

    args: a ``Rows`` (each chunk's rows built when it starts) or pytrees whose array leaves
    share a leading run axis. fn: a batched function of them (a ``Kernel``, or any callable
    when run locally) returning a NamedTuple of arrays with that run axis. Chunk ``k`` is rows
    ``[k * c, (k + 1) * c)`` with ``c = balanced_chunk(runs, chunk_size)`` (as many chunks as
    ``chunk_size`` gives, as little padding as possible), padded to a multiple of the local
    device count (so it shards evenly; every chunk has one shape and ``fn`` compiles once).
    ``progress(done_runs, total_runs)`` is called after each chunk.

    store: a ``legjax.cube.store.SweepStore``: its chunk size wins, its finished chunks are skipped
    and every new one is saved as soon as it is done. executor: None (this process) or an
    object with ``map(fn, args, bounds, todo, size, finish)`` (``legjax.cluster``).
    collect: False (with a store) returns None instead of every run's results, which then
    stay in the store only (``io.write_store_cube`` assembles the cube region by region).
    Returns the NamedTuple's fields as numpy arrays with a leading run axis.
    """
    runs = n_rows(args)
    if store is not None:
        chunk_size = store.chunk_size
    else:
        chunk_size = balanced_chunk(runs, chunk_size)
    bounds = Bounds(runs, chunk_size)
    ndev = len(jax.local_devices())
    size = -(-min(chunk_size, runs) // ndev) * ndev
    done = store.done() if store is not None else set()
    todo = (k for k in range(len(bounds)) if k not in done)
    finished = sum(bounds[k][1] - bounds[k][0] for k in done)
    parts: dict[int, dict] = {}
    if progress is not None and finished:
        progress(finished, runs)

    def finish(k: int, out: dict[str, np.ndarray]) -> None:
        nonlocal finished
        if store is not None:
            store.write(k, out)
        else:
            parts[k] = out
        finished += bounds[k][1] - bounds[k][0]
        if progress is not None:
            progress(finished, runs)

    if executor is None:
        for k in todo:
            finish(k, run_chunk(fn, args, *bounds[k], size))
    else:
        executor.map(fn, args, bounds, list(todo), size, finish)
    if store is not None:
        return store.assemble() if collect else None
    ordered = [parts[k] for k in range(len(bounds))]
    return {f: np.concatenate([p[f] for p in ordered]) for f in ordered[0]}


def run_chunks(
    state: LegState,
    params: StepParams,
    *,
    n_transient: int,
    n_window: int,
    chunk_size: int,
    ref: int = 0,
    progress=None,
    **kw,
) -> dict[str, np.ndarray]:
    """Run every row of ``state`` / ``params`` in chunks of at most ``chunk_size`` runs
    (``map_chunks``; ``kw``: its ``store`` and ``executor``).

    The chunk is rounded up to a multiple of the local device count and sharded over the
    devices. ``progress(done_runs, total_runs)`` is called after each chunk. Returns the
    ``RunResult`` fields as numpy arrays with a leading run axis.
    """
    fn = Kernel("legjax.engine.simulate", "compiled_batch", (n_transient, n_window, ref))
    return map_chunks(fn, (state, params), chunk_size=chunk_size, progress=progress, **kw)


def run_rows(
    grid: Rows,
    *,
    n_transient: int,
    n_window: int,
    chunk_size: int,
    ref: int = 0,
    progress=None,
    events: bool = False,
    **kw,
) -> dict[str, np.ndarray] | None:
    """``run_chunks`` over the runs of ``grid`` (``pair_rows`` / ``network_rows``), each
    chunk's inputs built when it starts (``kw``: ``map_chunks``' store, executor, collect;
    ``events``: ``run_batch``'s)."""
    fn = Kernel("legjax.engine.simulate", "compiled_batch",
                (n_transient, n_window, ref, 1, events))  # fmt: skip
    return map_chunks(fn, grid, chunk_size=chunk_size, progress=progress, **kw)


@float64
def onset_steps(state: LegState, params: StepParams, n_steps: int, max_onsets: int) -> np.ndarray:
    """Diagnostic: step indices of the first ``max_onsets`` protraction onsets of every leg.

    Runs the same ``model.step`` for ``n_steps`` steps, storing the per-step onset flags (so
    memory grows with ``runs * n_steps``: for tests and small checks, not sweeps).
    state, params: batched with a leading run axis. Returns (runs, legs, max_onsets) int64,
    padded with -1.
    """

    def one(s, q):
        def body(c, _):
            c, on, _ = step(c, q)
            return c, on

        return jax.lax.scan(body, s, None, length=n_steps)[1]

    flags = np.asarray(jax.jit(jax.vmap(one))(state, params))  # (runs, steps, legs)
    runs, _, legs = flags.shape
    out = np.full((runs, legs, max_onsets), -1, np.int64)
    for r in range(runs):
        for leg in range(legs):
            idx = np.flatnonzero(flags[r, :, leg])[:max_onsets]
            out[r, leg, : len(idx)] = idx
    return out
