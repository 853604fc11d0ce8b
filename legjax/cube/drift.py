"""Euler phase drift of a pair: which speeds drift under the paper's protocol, and by how much.

Mechanism (``docs/numerics.md``, "Euler drift"). Let ``n = D / (v_p dt)`` be a whole number
(200 at the paper's dt = 0.01) and ``r = vbar v_p dt <= v_p dt`` the retraction step. A leg
that switches to protraction ``e`` below the PEP (``0 <= e < r``) protracts for ``n + [e > 0]``
steps and overshoots the AEP by ``e_a = v_p dt [e > 0] - e``; its retraction then lasts
``ceil((D + e_a) / r)`` steps. Summed over ``K`` cycles of which ``H`` start with an exact
landing on the PEP (``e = 0``, a *knife edge*), a leg takes

    sum of periods = K P_g - H (1 + 1/vbar) + (e_K - e_0) / r   steps,
    P_g = (n + 1)(1 + 1/vbar)                                    (the generic period).

A receiver whose position never lands exactly on a threshold (H = 0) thus runs at ``P_g`` on
average, and on the neutral continua of Sigma_r* (its PEP is IPEP at its onsets) nothing pulls
it back. The sender starts *on* the lattice (at IPEP, so its first protraction lands on the
AEP), and where ``n / vbar`` is also a whole number every later switch lands exactly in exact
arithmetic; in floats, each landing is decided by the rounding of the running sum. Each
landing shortens the sender's cycle by ``1 + 1/vbar`` steps, so the receiver's relative phase
advances by ``(1 + 1/vbar) / P_g = 1 / (n + 1)`` cycles per landing. After the sender's k-th
onset at step ``t_k`` the advance is

    Delta_k = (lambda_k - lambda_1) / P_g,     lambda_k = k P_g - t_k               (D1)

(``lambda`` is the sender's lead in steps over a free receiver; cycle 1 is the reference,
since the start at IPEP is a landing common to every speed). A run's window phase is the
circular mean over its window cycles, so the whole density moves by the window mean

    S = mean over window cycles k of Delta_k                                        (D2)

and the Euler density lies ``W1(p*, p*(. - S)) <= |S|`` from the theory's ``p*``, plus the
O(dt) bias of every switch: a receiver's onset is recorded up to about one step late against
the sender's, ``0 <= b <~ 1/(n + 1)`` cycles, half that on average over its starts (measured
at dt = 0.01: the median per-run Euler-minus-exact phase at speeds without landings is 0.0025
= 1/(2 (n + 1)); the measured W1 exceeds ``w`` by 0.0003-0.0052 on 2051 speeds, the finite
window's exact-vs-theory distance, up to 0.0017, included). The prediction, with
``w = W1(p*, p*(. - S))`` and the drift threshold ``theta`` (one bin, 0.0075):

    drifts      iff  w + 1/(2 (n + 1)) > theta                                      (D3)
    certain     iff  w > theta  or  w + 1/(n + 1) <= theta   (outside the bias band)

``sender_advance`` computes (D1)-(D2) from the sender alone (one uncoupled leg, the numpy
baseline's float arithmetic: the rounding decides the landings, so no closed form in vbar can);
``predict_drift`` applies (D3) to a density. Checked against the measured W1 on 2051 speeds
(``python experiments/euler_drift.py``; ``tests/test_euler_drift.py``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from legjax.cube.compare import circular_w1
from legjax.engine import reference


class SenderAdvance(NamedTuple):
    """Per speed (n,): ``shift`` S of (D2) in cycles; ``final`` Delta_k at the last closed
    cycle; ``landings`` H, cycles after the first whose period is at most ``P_g - 1`` steps
    (a protraction of n steps: a knife-edge landing at the PEP); ``period`` P_g in steps;
    ``n`` = D / (v_p dt), the steps of an exact protraction."""

    shift: np.ndarray
    final: np.ndarray
    landings: np.ndarray
    period: np.ndarray
    n: int


class DriftPrediction(NamedTuple):
    """Per speed (n,): ``shift`` S (cycles); ``w1`` the W1(p*, p*(. - S)) of (D3) before the
    bias; ``drifts`` and ``certain`` (bool) as in (D3); ``landings`` H."""

    shift: np.ndarray
    w1: np.ndarray
    drifts: np.ndarray
    certain: np.ndarray
    landings: np.ndarray


def _whole_steps(D: float, vp: float, dt: float) -> int:
    n = D / (vp * dt)
    if abs(n - round(n)) > 1e-9 * n:
        raise ValueError(f"D / (v_p dt) = {n:.6g} is not a whole number of steps")
    return round(n)


def sender_advance(
    vbar: ArrayLike,
    dt: float,
    n_transient: int,
    n_window: int,
    *,
    vp: float = 1.0,
    iaep: float = 1.0,
    ipep: float = -1.0,
    dtype=np.float64,
) -> SenderAdvance:
    """Phase advance (D1)-(D2) of a free receiver against the pair's sender, per speed.

    vbar: (n,) speeds in (0, 1] (``|v_r| <= v_p``: one protraction step covers any
    undershoot); dt with ``D / (v_p dt)`` a whole number; n_transient, n_window in steps (the
    sweep's); dtype the sweep's float type (float32 rounds differently). The sender is the
    numpy baseline's leg 0 (``legjax.engine.reference``), uncoupled like in every pair run.
    """
    v = np.atleast_1d(np.asarray(vbar, np.float64))
    if np.any(v <= 0) or np.any(v > 1):
        raise ValueError("sender_advance needs 0 < vbar <= 1")
    n = _whole_steps(abs(iaep - ipep), vp, dt)
    steps = int(n_transient) + int(n_window)
    inp = reference.pair_inputs(v, 0.0, 1, ipep, True, vp, dt, ipep=ipep)
    out = reference.run(**inp, iaep=iaep, ipep=ipep, n_transient=n_transient,
                        n_window=n_window, dtype=dtype, record_onsets=steps // n + 2)  # fmt: skip
    pg = (n + 1) * (1 + 1 / v)
    shift, final, landings = (np.full(len(v), np.nan) for _ in range(3))
    for i, row in enumerate(out["onsets"][:, 0]):
        t = np.concatenate([[0], row[row >= 0]])  # t_0 = 0: the start at IPEP
        if len(t) < 3:
            continue
        lead = np.arange(len(t)) * pg[i] - t  # lambda_k of (D1)
        delta = (lead - lead[1]) / pg[i]
        window = t[:-1] >= n_transient  # cycle k is closed by t_{k+1}
        shift[i] = delta[:-1][window].mean() if window.any() else np.nan
        final[i] = delta[-1]
        landings[i] = np.sum(np.diff(t)[1:] <= pg[i] - 1 + 1e-9)
    return SenderAdvance(shift, final, landings, pg, n)


def shifted_w1(density: ArrayLike, shift: ArrayLike, bin_width: float) -> np.ndarray:
    """Circular W1 (cycles) between binned densities ``(n, bins)`` and the same densities
    moved by ``shift (n,)`` cycles (each bin's mass split linearly between the two bins it
    lands on). Never exceeds ``|shift|``."""
    p = np.atleast_2d(np.asarray(density, float))
    s = np.broadcast_to(np.asarray(shift, float), p.shape[:1])
    out = np.full(len(p), np.nan)
    for i, (row, si) in enumerate(zip(p, s, strict=True)):
        if not np.isfinite(si):
            continue
        j = int(np.floor(si / bin_width))
        f = si / bin_width - j
        moved = (1 - f) * np.roll(row, j) + f * np.roll(row, j + 1)
        out[i] = circular_w1(row, moved, bin_width)
    return out


def predict_drift(
    vbar: ArrayLike,
    density: ArrayLike,
    *,
    dt: float,
    n_transient: int,
    n_window: int,
    bin_width: float,
    threshold: float | None = None,
    **sender,
) -> DriftPrediction:
    """Criterion (D3): speed i drifts iff ``W1(p*_i, p*_i(. - S_i)) + 1/(2 (n + 1)) > threshold``.

    vbar: (n,); density: (n, bins) the theory's binned p* per speed (``legjax theory``);
    threshold defaults to ``bin_width``; ``sender`` goes to :func:`sender_advance` (vp, iaep,
    ipep, dtype). ``certain`` marks the speeds the O(dt) bias (< 1/(n + 1)) cannot flip.
    """
    adv = sender_advance(vbar, dt, n_transient, n_window, **sender)
    w1 = shifted_w1(density, adv.shift, bin_width)
    thr = bin_width if threshold is None else threshold
    bias = 1.0 / (adv.n + 1)  # one step per protraction of n + 1
    certain = (w1 > thr) | (w1 + bias <= thr)
    return DriftPrediction(adv.shift, w1, w1 + bias / 2 > thr, certain, adv.landings)
