"""Exact event-driven integration of any leg network (``integrate.method = "exact"``).

Normative: ``docs/exact-network-spec.md``. Between events every position is linear in time and
every PEP / AEP is affine in the senders' positions (M3, M4) or constant on a piece (M1, M2,
M2T), so the next event is the smallest root of a few linear equations: a leg meeting its
threshold, an M2 sender entering or leaving the window, a duration entry expiring. At an event
instant, simultaneous rounds switch every leg that meets its threshold (taken from the state at
the start of the round, the Euler step's order) until none does; chatter pins and a per-leg,
per-reference-cycle switch budget end every cascade and every Zeno sequence.

Implementation choice: one run is a plain Python event loop over small float64 numpy arrays
(``_Run``), mapped over the runs of a chunk (``run_batch``). A JAX vectorisation across runs
(a ``while_loop`` with rounds inside) would be faster but harder to get right in the time
available; correctness first. The engine is always float64 (``integrate.dtype`` is ignored:
there is no step lattice to make float32 worth having, ``docs/exact.md``).
Results have the fields ``legjax.cube.io.make_cube`` reads (``ExactNetResult``), so the cube
schema and protocol are those of the Euler network cubes.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from legjax.engine import simulate
from legjax.network import CHANNELS

MAX_EVENTS = 64  # default per-leg switch budget per reference cycle (``integrate.max_events``)
TIE_TOL = 1e-12  # candidate event times this close (time units) form one instant
_ABOVE, _INSIDE, _BELOW = 0, 1, 2  # M2 window flag of a retracting sender
_FREE, _CHAT, _BUDGET = 0, 1, 2  # pin kinds
_M4, _M2T = CHANNELS.index("M4"), CHANNELS.index("M2T")


class Static(NamedTuple):
    """Run settings shared by every run of a sweep (hashable: a ``simulate.Kernel`` arg).

    ref: reference leg index. vp, iaep, ipep, c: model constants. transient, window: time
    units; the run ends at ``transient + window``. max_events: per-leg switch budget per
    reference cycle. durations: ``((j, i, duration), ...)`` of the M2T entries.
    tie_tol: time tolerance that merges candidate events into one instant.
    """

    ref: int = 0
    vp: float = 1.0
    iaep: float = 1.0
    ipep: float = -1.0
    c: float = 0.1
    transient: float = 100.0
    window: float = 200.0
    max_events: int = MAX_EVENTS
    durations: tuple[tuple[int, int, float], ...] = ()
    tie_tol: float = TIE_TOL


class Trace(NamedTuple):
    """Every switch of one run, in processing order (for tests and diagnostics).

    time: (E,) float, leg: (E,) int, kind: (E,) int (1 onset, 0 switch to retraction,
    2 chatter pin, 3 budget pin), instant: (E,) int, index of the instant; x: (E,) float,
    the leg's position after the switch (the pin position for pins).
    """

    time: np.ndarray
    leg: np.ndarray
    kind: np.ndarray
    instant: np.ndarray
    x: np.ndarray


class ExactNetResult(NamedTuple):
    """Per-run results (batched: leading ``runs`` axis), field-compatible with
    ``simulate.RunResult`` for ``io.make_cube`` (P = L - 1 phased legs, L legs).

    phase, resultant: (P,) float, NaN when no window cycle was defined.
    cycles, undefined: (P,) int32, window cycles with / without a defined phase.
    onsets: (L,) int32, onsets per leg in the window cycles (chatter pins included).
    chatter: () int32, chatter events (pins, any leg) in the window cycles, +1 if ``zeno``.
    zeno: () int32, 1 if the run stopped early (reference over budget, or instant cap).
    events: () int32, instants processed.
    x, prot: (L,) state at the end of the run (or where it stopped).
    """

    phase: np.ndarray
    resultant: np.ndarray
    cycles: np.ndarray
    undefined: np.ndarray
    onsets: np.ndarray
    chatter: np.ndarray
    zeno: np.ndarray
    events: np.ndarray
    x: np.ndarray
    prot: np.ndarray


class _Run:
    """The event loop of one run (``docs/exact-network-spec.md``); ``run()`` fills the logs."""

    def __init__(self, x0, prot0, vbar: float, alpha, s: Static):
        a = np.asarray(alpha, np.float64)
        L = a.shape[1]
        self.s, self.L = s, L
        self.D = abs(s.iaep - s.ipep)
        self.ur = float(vbar) * s.vp
        self.lo, self.hi = (1.0 - s.c) * s.iaep, s.iaep
        self.a1, self.a2, self.a3 = a[0], a[1], a[2]
        zero = np.zeros((L, L))
        self.a4 = a[_M4] if a.shape[0] > _M4 else zero
        self.a2t = a[_M2T] if a.shape[0] > _M2T else zero
        self.has4 = bool(np.any(self.a4 != 0))
        self.apep = np.concatenate([self.a1, self.a2, self.a3])  # (3 L, L): M1-M3 stacked
        self._m = np.zeros(3 * L)
        self._iaep, self._zero = np.full(L, s.iaep), np.zeros(L)
        self.dur = np.full((L, L), np.inf)
        for j, i, d in s.durations:
            self.dur[j, i] = d
        self.tmask = (self.a2t != 0) & np.isfinite(self.dur)
        self.has_t = bool(self.tmask.any())
        self.m2_send = np.any(self.a2 != 0, axis=1) & (self.lo < self.hi)
        self.senders = np.any(a != 0, axis=0)  # (L, L): senders[j, i], j acts on i
        x = np.array(x0, np.float64)
        prot = np.array(prot0, bool)
        self.x, self.prot = x, prot
        self.pin = np.zeros(L, np.int8)
        # A leg starting to retract at x has switched (iaep - x) / ur ago (model.initial_timer).
        self.tsw = np.where(prot, -1e300, -(s.iaep - x) / self.ur)  # "long ago"
        self.win = self._win_of(x)
        self.tact = ~prot[:, None] & (self.tsw[:, None] + self.dur > 0) & self.tmask
        self.t = 0.0
        self.budget = np.zeros(L, np.int64)
        self.forced = np.zeros(L, bool)
        self.log: list[tuple] = []  # (time, leg, kind, instant, x after the switch)
        self.ref_onsets: list[tuple[int, float]] = []  # (instant, time)
        self.zeno = 0
        self.instants = 0

    def _win_of(self, x):
        return np.where(x > self.hi, _ABOVE, np.where(x > self.lo, _INSIDE, _BELOW))

    def vel(self):
        return np.where(self.pin != _FREE, 0.0, np.where(self.prot, self.s.vp, -self.ur))

    def thresholds(self):
        """``(pep, aep)`` (L,) each from the current state (eq. 5, the channels)."""
        s, L, ret = self.s, self.L, ~self.prot
        m = self._m
        m[:L] = self.prot
        m[L : 2 * L] = ret & (self.win == _INSIDE)
        m[2 * L :] = ret * ((s.iaep - self.x) / self.D)
        pep = s.ipep + m @ self.apep
        if self.has_t:
            pep = pep + (self.tact * self.a2t).sum(axis=0)
        if self.has4:
            return pep, s.iaep + (ret * ((self.x - s.iaep) / self.D)) @ self.a4
        return pep, self._iaep

    def rates(self):
        """``(dpep, daep)`` (L,): the thresholds' rates of change between events."""
        r3 = (~self.prot) * (-self.vel() / self.D)  # d m3 / dt; d m4 / dt = -r3
        return r3 @ self.a3, (-(r3 @ self.a4) if self.has4 else self._zero)

    def _to_retraction(self, mask):
        """Bookkeeping of a switch to retraction (or a pin): timer, window flag."""
        self.tsw[mask] = self.t
        self.win[mask] = self._win_of(self.x[mask])
        self.tact[mask] = self.tmask[mask]

    def instant(self, k: int) -> bool:
        """Simultaneous rounds at the current time (instant index k); False if the run
        must stop (reference over budget)."""
        L, ref, me = self.L, self.s.ref, self.s.max_events
        acted = np.zeros(L, np.int64)
        pinned_now = np.zeros(L, bool)
        for rnd in range(2 * L + 2):
            pep, aep = self.thresholds()
            free = self.pin == _FREE
            to_ret = self.prot & free & (self.x >= aep)
            to_pro = ~self.prot & free & (self.x <= pep)
            if rnd == 0:
                to_ret |= self.forced & self.prot & free
                to_pro |= self.forced & ~self.prot & free
            due = to_ret | to_pro
            if not due.any():
                return True
            chat = due & ((to_pro & (pep > aep)) | (acted > 0))
            if to_pro[ref] and not chat[ref]:  # the reference's onset opens a new cycle
                self.ref_onsets.append((k, self.t))
                self.budget[:] = 0
                rel = (self.pin == _BUDGET) & ~pinned_now
                self.pin[rel] = _FREE
            over = due & ~chat & (self.budget >= me)
            if over[ref]:
                self.zeno = 1
                return False
            normal = due & ~chat & ~over
            pin = chat | over
            self.x = np.where(pin, aep, self.x)
            for i in np.flatnonzero(due):
                kind = 2 if chat[i] else 3 if over[i] else int(to_pro[i])
                self.log.append((self.t, int(i), kind, k, float(self.x[i])))
            self.prot = (self.prot & ~(normal & to_ret)) | (normal & to_pro)
            self.prot = self.prot & ~pin
            self.pin[chat] = _CHAT
            self.pin[over] = _BUDGET
            self._to_retraction((normal & to_ret) | pin)
            pinned_now |= pin
            self.budget += normal | chat
            acted += due
            # A switch or pin of a sender releases its receivers' chatter pins (not new ones).
            rel = self.senders[due].any(axis=0) & (self.pin == _CHAT) & ~pinned_now
            self.pin[rel] = _FREE
        raise AssertionError("cascade did not end within 2 L rounds")  # spec: cannot happen

    def advance(self, t_end: float) -> bool:
        """Move to the next event instant (positions, snaps, window / timer flags); False
        when the run reaches ``t_end`` first."""
        s, tol = self.s, self.s.tie_tol
        pep, aep = self.thresholds()
        dpep, daep = self.rates()
        free = self.pin == _FREE
        inf = np.inf
        with np.errstate(divide="ignore", invalid="ignore"):
            c_pro, c_ret = s.vp - daep, self.ur + dpep
            tau_pro = np.where(c_pro > 0, np.maximum(aep - self.x, 0) / c_pro, inf)
            tau_ret = np.where(c_ret > 0, np.maximum(self.x - pep, 0) / c_ret, inf)
        tau = np.where(free, np.where(self.prot, tau_pro, tau_ret), inf)
        moving = self.m2_send & free & ~self.prot
        edge = np.where(self.win == _ABOVE, self.hi, self.lo)
        tau_w = np.where(moving & (self.win != _BELOW), (self.x - edge) / self.ur, inf)
        with np.errstate(invalid="ignore"):
            tau_t = np.where(self.tact, self.tsw[:, None] + self.dur - self.t, inf)
        tmin = min(tau.min(), tau_w.min(), tau_t.min())
        if self.t + tmin >= t_end:
            self.x = self.x + self.vel() * (t_end - self.t)
            self.t = t_end
            return False
        sw, ww, tt = tau <= tmin + tol, tau_w <= tmin + tol, tau_t <= tmin + tol
        self.x = self.x + self.vel() * tmin
        self.t += tmin
        # Snap the switching legs onto their thresholds on the advanced state (the left limit:
        # flags unchanged), so round 1 sees the meeting exactly.
        pep, aep = self.thresholds()
        self.x = np.where(sw, np.where(self.prot, aep, pep), self.x)
        self.x = np.where(ww, edge, self.x)
        self.win = np.where(ww, np.where(self.win == _ABOVE, _INSIDE, _BELOW), self.win)
        self.tact = self.tact & ~tt
        hit = (ww[:, None] & (self.a2 != 0)).any(axis=0) | tt.any(axis=0)
        self.pin[hit & (self.pin == _CHAT)] = _FREE
        self.forced = sw & ~hit
        return True

    def run(self) -> None:
        s = self.s
        t_end = s.transient + s.window
        period = self.D / s.vp + self.D / self.ur
        cap = s.max_events * self.L * (int(t_end / period) + 2)
        k = 0
        while True:
            ok = self.instant(k)
            k += 1
            self.instants = k
            if not ok:
                return
            if k > cap:
                self.zeno = 1
                return
            if not self.advance(t_end):
                return

    def trace(self) -> Trace:
        a = np.array(self.log, dtype=np.float64).reshape(-1, 5)
        i = a[:, 1:4].astype(int)
        return Trace(a[:, 0], i[:, 0], i[:, 1], i[:, 2], a[:, 4])


def _reduce(r: _Run) -> dict[str, np.ndarray]:
    """Phase statistics of a finished run (``docs/exact-network-spec.md``, phases)."""
    s, L = r.s, r.L
    tr = r.trace()
    phased = [i for i in range(L) if i != s.ref]
    P = len(phased)
    s_cos, s_sin = np.zeros(P), np.zeros(P)
    cycles, undefined = np.zeros(P, np.int32), np.zeros(P, np.int32)
    onsets = np.zeros(L, np.int32)
    chatter = 0
    ri = np.array([k for k, _ in r.ref_onsets], np.int64)
    rt = np.array([t for _, t in r.ref_onsets], np.float64)
    end = s.transient + s.window
    is_on = (tr.kind == 1) | (tr.kind == 2)
    is_chat = tr.kind >= 2
    for k in range(len(rt) - 1):
        if not (rt[k] >= s.transient and rt[k + 1] < end):
            continue
        inside = (tr.instant >= ri[k]) & (tr.instant < ri[k + 1])
        chatter += int(np.sum(inside & is_chat))
        onsets += np.bincount(tr.leg[inside & is_on], minlength=L).astype(np.int32)
        for p, i in enumerate(phased):
            mine = inside & (tr.leg == i)
            on = np.flatnonzero(mine & is_on)
            if len(on) == 1 and not np.any(mine & is_chat):
                phi = (tr.time[on[0]] - rt[k]) / (rt[k + 1] - rt[k])
                s_cos[p] += math.cos(2 * math.pi * phi)
                s_sin[p] += math.sin(2 * math.pi * phi)
                cycles[p] += 1
            else:
                undefined[p] += 1
    phase, resultant = _circular(s_cos, s_sin, cycles)
    return dict(
        phase=phase, resultant=resultant, cycles=cycles, undefined=undefined, onsets=onsets,
        chatter=np.int32(chatter + r.zeno), zeno=np.int32(r.zeno), events=np.int32(r.instants),
        x=r.x.copy(), prot=r.prot.copy(),
    )  # fmt: skip


def _circular(s_cos, s_sin, cycles):
    """numpy twin of ``simulate.circular_summary`` (no JAX dispatch per run)."""
    phase = np.mod(np.arctan2(s_sin, s_cos) / (2 * math.pi), 1.0)
    phase = np.where(phase >= 1.0, 0.0, phase)
    resultant = np.hypot(s_cos, s_sin) / np.maximum(cycles, 1)
    none = cycles == 0
    return np.where(none, np.nan, phase), np.where(none, np.nan, resultant)


def run_one(x0, prot0, vbar, alpha, s: Static) -> dict[str, np.ndarray]:
    """One run: x0, prot0 (L,) initial state at t = 0; vbar () speed; alpha (K, L, L)
    coupling tensor (``Network.tensor``). Returns the ``ExactNetResult`` fields of the run."""
    r = _Run(x0, prot0, float(vbar), alpha, s)
    r.run()
    return _reduce(r)


def trace(x0, prot0, vbar, alpha, s: Static) -> Trace:
    """Every switch of one run up to ``s.transient + s.window`` (diagnostic)."""
    r = _Run(x0, prot0, float(vbar), alpha, s)
    r.run()
    return r.trace()


def run_batch(x, prot, vbar, alpha, *, static: Static) -> ExactNetResult:
    """``run_one`` over a leading run axis: x, prot (runs, L), vbar (runs,),
    alpha (runs, K, L, L). Returns an ``ExactNetResult`` of numpy arrays."""
    rows = [run_one(x[n], prot[n], vbar[n], alpha[n], static) for n in range(len(vbar))]
    return ExactNetResult(**{f: np.stack([r[f] for r in rows]) for f in ExactNetResult._fields})


@functools.cache
def compiled_batch(static: Static) -> Callable:
    """The batch function for ``simulate.Kernel`` (named as the JAX engines' factories)."""
    return functools.partial(run_batch, static=static)


def static_of(cfg) -> Static:
    """``Static`` settings of a validated network ``Config``."""
    net = cfg.network
    return Static(
        ref=net.ref, vp=cfg.vp, iaep=cfg.iaep, ipep=cfg.ipep, c=cfg.c, transient=cfg.transient,
        window=cfg.window, max_events=cfg.max_events, durations=net.durations(),
    )  # fmt: skip


def network_grid(cfg) -> tuple[tuple, tuple[int, ...], Static]:
    """Flat runs of a network sweep in the Euler grid's C order over ``(alpha, vbar, ic)``
    (``simulate.network_grid``: same initial states and tensors). Returns
    ``((x, prot, vbar, alpha), grid_shape, static)``."""
    net = cfg.network
    x0, prot0 = net.initial_states(cfg.ipep, cfg.iaep)
    na, nv, ni = len(cfg.alpha), len(cfg.vbar), net.n_ic
    shape = (na, nv, ni)
    tensors = np.stack([np.stack([net.tensor(v, a) for v in cfg.vbar]) for a in cfg.alpha])
    runs = na * nv * ni
    alpha = np.broadcast_to(tensors[:, :, None], (na, nv, ni, *tensors.shape[2:]))
    alpha = np.ascontiguousarray(alpha.reshape(runs, *tensors.shape[2:]), np.float64)
    vbar = np.broadcast_to(np.asarray(cfg.vbar, np.float64)[None, :, None], shape).ravel().copy()
    x = np.broadcast_to(x0, (na * nv, *x0.shape)).reshape(runs, -1).astype(np.float64)
    prot = np.broadcast_to(prot0, (na * nv, *prot0.shape)).reshape(runs, -1).copy()
    return (x, prot, vbar, alpha), shape, static_of(cfg)


def run_sweep_results(cfg, progress: Callable | None = None, **kw):
    """Every run of the network sweep ``cfg``: ``(results, grid_shape)`` for ``io.make_cube``
    (chunks, store and executor as the other engines: ``simulate.map_chunks``)."""
    args, shape, static = network_grid(cfg)
    fn = simulate.Kernel("legjax.engine.exact_network", "compiled_batch", (static,))
    results = simulate.map_chunks(fn, args, chunk_size=cfg.chunk_size, progress=progress, **kw)
    return results, shape
