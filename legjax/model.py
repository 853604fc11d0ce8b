"""Leg oscillators and coordination mechanisms: one pure Euler step (paper eqs. 1-5).

A leg is a hybrid oscillator (eq. 1): position ``x`` and a discrete velocity, ``v_p > 0`` while
protracting and ``v_r = -vbar * v_p < 0`` while retracting, switching at the AEP (constant,
``iaep``) and at the PEP, which the mechanisms M1-M3 (eqs. 2-4) of the sending legs shift
through the coupling tensor ``alpha[k, sender, receiver]`` (eq. 5).

The step knows nothing of grids: it advances one run. ``legjax.simulate`` is the one place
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

MECHANISMS = (1, 2, 3)


class LegState(NamedTuple):
    """State of all legs of one run.

    x: (legs,) float, position in leg-centred coordinates.
    prot: (legs,) bool, True while protracting (velocity v_p), False while retracting.
    """

    x: jax.Array
    prot: jax.Array


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class StepParams:
    """Parameters of one run's Euler step; swept quantities are array leaves.

    dxp: () float, ``v_p * dt`` (computed once so the step is a single addition: no fused
        multiply-add can change the rounding against the numpy baseline).
    dxr: () float, ``v_r * dt = -vbar * v_p * dt``.
    alpha: (3, legs, legs) float, ``alpha[k, j, i]``: strength of mechanism k+1 from leg j to
        leg i (eq. 5). Only the entries listed in ``pattern`` are read.
    iaep, ipep, c: static floats (IAEP, IPEP, M2 window constant c of eq. 3).
    pattern: static tuple of ``(k, j, i)`` entries that may be nonzero, in the summation
        order of eq. 5 (increasing k, then j). Skipping structural zeros keeps a pair's step
        at one multiply-add instead of 3 L^2.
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


def coupling_pattern(alpha) -> tuple[tuple[int, int, int], ...]:
    """Static list of ``(k, j, i)`` where ``alpha[..., k, j, i]`` is nonzero for some run.

    alpha: (..., 3, legs, legs) concrete array (numpy or jax).
    """
    a = np.asarray(alpha)
    nz = np.any(a != 0, axis=tuple(range(a.ndim - 3)))
    return tuple((int(k), int(j), int(i)) for k, j, i in zip(*np.nonzero(nz), strict=False))


def mechanism_output(k: int, state: LegState, p: StepParams, j: int) -> jax.Array:
    """M_{k+1}(x_j, xdot_j) of the sending leg j (eqs. 2-4), as a float.

    M1 = 1 while protracting; M2 = 1 while retracting inside the position window
    (1 - c) IAEP <= x <= IAEP (clock-free, eq. 3); M3 = (IAEP - x) / D while retracting.
    """
    x, prot = state.x[j], state.prot[j]
    if k == 0:
        return prot.astype(x.dtype)
    if k == 1:
        inside = ((1.0 - p.c) * p.iaep <= x) & (x <= p.iaep)
        return (~prot & inside).astype(x.dtype)
    if k == 2:
        return jnp.where(prot, jnp.zeros_like(x), (p.iaep - x) / abs(p.iaep - p.ipep))
    raise ValueError(f"mechanism index k={k} not in 0..2")


def pep(state: LegState, p: StepParams) -> jax.Array:
    """PEP of every leg (eq. 5): IPEP plus the mechanisms of its senders.

    Returns (legs,) float. Terms are added from IPEP in the order of ``p.pattern``.
    """
    legs = state.x.shape[0]
    peps = [jnp.full_like(state.x[0], p.ipep) for _ in range(legs)]
    cache: dict[tuple[int, int], jax.Array] = {}
    for k, j, i in p.pattern:
        if (k, j) not in cache:
            cache[(k, j)] = mechanism_output(k, state, p, j)
        peps[i] = peps[i] + p.alpha[k, j, i] * cache[(k, j)]
    return jnp.stack(peps)


def step(state: LegState, p: StepParams) -> tuple[LegState, jax.Array, jax.Array]:
    """One explicit Euler step of every leg (eq. 1 with eq. 5).

    Returns ``(new_state, onset, pep)``: onset (legs,) bool is True for a leg that switched to
    protraction in this step (a protraction onset at time n * dt); pep (legs,) float is the
    PEP the switch was tested against. A receiver feels its PEP only while retracting.

    Euler can switch a leg at most once per step, so a leg whose PEP lies above its AEP
    (coupling near D) chatters with a period of a few steps but never loops: the reducers
    count such onsets as chatter.
    """
    x, prot = state
    peps = pep(state, p)
    to_ret = prot & (x >= p.iaep)
    to_pro = ~prot & (x <= peps)
    prot = (prot & ~to_ret) | to_pro
    x = x + jnp.where(prot, p.dxp, p.dxr)
    return LegState(x, prot), to_pro, peps
