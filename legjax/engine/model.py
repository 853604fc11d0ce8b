"""Leg oscillators and coordination mechanisms: one pure Euler step (paper eqs. 1-5).

A leg is a hybrid oscillator (eq. 1): position ``x`` and a discrete velocity, ``v_p > 0`` while
protracting and ``v_r = -vbar * v_p < 0`` while retracting, switching at the AEP (constant,
``iaep``) and at the PEP, which the mechanisms M1-M3 (eqs. 2-4) of the sending legs shift
through the coupling tensor ``alpha[k, sender, receiver]`` (eq. 5).

The step knows nothing of grids: it advances one run. ``legjax.engine.simulate`` is the one place
that batches it. The update order inside a step is normative (``docs/euler-spec.md``): every
``M_k`` is computed from the state at the start of the step, then every leg that meets its
threshold switches, then every position moves by its (new) velocity times ``dt``.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from legjax.network import CHANNELS

MECHANISMS = (1, 2, 3)
M4, M2T = CHANNELS.index("M4"), CHANNELS.index("M2T")
_NEVER = 2**30  # "switched to retraction long ago": a timer value past any M2 duration


class LegState(NamedTuple):
    """State of all legs of one run.

    x: (legs,) float, position in leg-centred coordinates.
    prot: (legs,) bool, True while protracting (velocity v_p), False while retracting.
    t: (legs,) int32 or None, steps since each leg's last switch to retraction; carried only
        when an M2 "duration" coupling reads it (``StepParams.durations``), else None.
    """

    x: jax.Array
    prot: jax.Array
    t: jax.Array | None = None


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class StepParams:
    """Parameters of one run's Euler step; swept quantities are array leaves.

    dxp: () float, ``v_p * dt`` (computed once so the step is a single addition: no fused
        multiply-add can change the rounding against the numpy baseline).
    dxr: () float, ``v_r * dt = -vbar * v_p * dt``.
    alpha: (K, legs, legs) float, ``alpha[k, j, i]``: strength of channel ``CHANNELS[k]``
        from leg j to leg i (eq. 5), K = 3 (M1-M3) or 5. Only entries in ``pattern`` are read.
    iaep, ipep, c: static floats (IAEP, IPEP, M2 window constant c of eq. 3).
    pattern: static tuple of ``(k, j, i)`` entries that may be nonzero, in the summation
        order of eq. 5 (increasing k, then j). Skipping structural zeros keeps a pair's step
        at one multiply-add instead of 3 L^2.
    durations: static ``((j, i, n), ...)``: the M2 "duration" entry j -> i is active for the
        first ``n`` steps after j switches to retraction (``n = floor(duration / dt)``, so the
        active time is a whole number of steps and never depends on accumulated rounding).
    """

    dxp: jax.Array
    dxr: jax.Array
    alpha: jax.Array
    iaep: float = dataclasses.field(default=1.0, metadata=dict(static=True))
    ipep: float = dataclasses.field(default=-1.0, metadata=dict(static=True))
    c: float = dataclasses.field(default=0.1, metadata=dict(static=True))
    pattern: tuple[tuple[int, int, int], ...] = dataclasses.field(
        default=(), metadata=dict(static=True)
    )
    durations: tuple[tuple[int, int, int], ...] = dataclasses.field(
        default=(), metadata=dict(static=True)
    )


def coupling_pattern(alpha) -> tuple[tuple[int, int, int], ...]:
    """Static list of ``(k, j, i)`` where ``alpha[..., k, j, i]`` is nonzero for some run.

    alpha: (..., 3, legs, legs) concrete array (numpy or jax).
    """
    a = np.asarray(alpha)
    nz = np.any(a != 0, axis=tuple(range(a.ndim - 3)))
    return tuple((int(k), int(j), int(i)) for k, j, i in zip(*np.nonzero(nz), strict=False))


def mechanism_output(k: int, state: LegState, p: StepParams, j: int, i: int = -1) -> jax.Array:
    """Output of channel ``CHANNELS[k]`` of the sending leg j (eqs. 2-4), as a float.

    M1 = 1 while protracting; M2 = 1 while retracting inside the position window
    (1 - c) IAEP <= x <= IAEP (clock-free, eq. 3); M3 = (IAEP - x) / D while retracting;
    M4 = (x - IAEP) / D while retracting (targeting, an AEP shift); M2T = 1 while retracting
    for the first n steps after the switch (n of the entry j -> i in ``p.durations``).
    """
    x, prot = state.x[j], state.prot[j]
    D = abs(p.iaep - p.ipep)
    if k == 0:
        return prot.astype(x.dtype)
    if k == 1:
        inside = ((1.0 - p.c) * p.iaep <= x) & (x <= p.iaep)
        return (~prot & inside).astype(x.dtype)
    if k == 2:
        return jnp.where(prot, jnp.zeros_like(x), (p.iaep - x) / D)
    if k == M4:
        return jnp.where(prot, jnp.zeros_like(x), (x - p.iaep) / D)
    if k == M2T:
        n = {(a, b): m for a, b, m in p.durations}[(j, i)]
        return (~prot & (state.t[j] <= n)).astype(x.dtype)
    raise ValueError(f"channel index k={k} not in 0..{len(CHANNELS) - 1}")


def _thresholds(state: LegState, p: StepParams, base: float, aep: bool) -> jax.Array:
    """``base`` plus the terms of ``p.pattern`` on the AEP channel (aep) or the PEP ones."""
    legs = state.x.shape[0]
    out = [jnp.full_like(state.x[0], base) for _ in range(legs)]
    cache: dict[tuple[int, int], jax.Array] = {}
    for k, j, i in p.pattern:
        if (k == M4) != aep:
            continue
        key = (k, j) if k != M2T else (k, j, i)  # an M2T output depends on its entry's n
        if key not in cache:
            cache[key] = mechanism_output(k, state, p, j, i)
        out[i] = out[i] + p.alpha[k, j, i] * cache[key]
    receivers = {i for k, _, i in p.pattern if (k == M4) == aep}
    if len(receivers) == 1:  # a pair: select the one row instead of stacking rows, which
        # XLA:CPU materialises in a pass of its own every step (1.1x on Fig. 4B)
        (i,) = receivers
        rows = jax.lax.broadcasted_iota(jnp.int32, state.x.shape, 0)
        return jnp.where(rows == i, out[i], jnp.asarray(base, state.x.dtype))
    return jnp.stack(out)


def pep(state: LegState, p: StepParams) -> jax.Array:
    """PEP of every leg (eq. 5): IPEP plus the PEP-channel mechanisms of its senders.

    Returns (legs,) float. Terms are added from IPEP in the order of ``p.pattern``.
    """
    return _thresholds(state, p, p.ipep, aep=False)


def aep(state: LegState, p: StepParams) -> jax.Array:
    """AEP of every leg: IAEP plus its senders' M4 (targeting) terms; (legs,) float."""
    return _thresholds(state, p, p.iaep, aep=True)


def has_aep_channel(p: StepParams) -> bool:
    return any(k == M4 for k, _, _ in p.pattern)


def initial_timer(x, prot, p: StepParams):
    """``LegState.t`` for initial positions ``x`` / flags ``prot`` (any equal shapes, last
    axis legs), or None when no M2 "duration" coupling needs it. A leg that starts retracting
    at x is taken to have switched (IAEP - x) / |v_r| ago, the time it would have needed from
    the IAEP (so M2T and M2 agree at t = 0 where the AEP is constant); a protracting one long
    ago."""
    if not p.durations:
        return None
    dxr = np.abs(np.asarray(p.dxr))[..., None]
    since = np.floor((p.iaep - np.asarray(x)) / dxr)
    return np.where(np.asarray(prot), _NEVER, np.clip(since, 0, _NEVER)).astype(np.int32)


def step(state: LegState, p: StepParams) -> tuple[LegState, jax.Array, jax.Array]:
    """One explicit Euler step of every leg (eq. 1 with eq. 5).

    Returns ``(new_state, onset, pep)``: onset (legs,) bool is True for a leg that switched to
    protraction in this step (a protraction onset at time n * dt); pep (legs,) float is the
    PEP the switch was tested against. A receiver feels its PEP only while retracting.

    Euler can switch a leg at most once per step, so a leg whose PEP lies above its AEP
    (coupling near D) chatters with a period of a few steps but never loops: the reducers
    count such onsets as chatter.
    """
    x, prot, t = state
    peps = pep(state, p)
    aeps = aep(state, p) if has_aep_channel(p) else p.iaep
    to_ret = prot & (x >= aeps)
    to_pro = ~prot & (x <= peps)
    prot = (prot & ~to_ret) | to_pro
    x = x + jnp.where(prot, p.dxp, p.dxr)
    if t is not None:
        t = jnp.minimum(jnp.where(to_ret, 0, t) + 1, _NEVER)
    return LegState(x, prot, t), to_pro, peps
