"""Independent, vectorised numpy implementation of ``docs/euler-spec.md``.

This module is deliberately self-contained (no jax, no other ``legjax`` module).
It is used

* as a test oracle: in float64 its protraction-onset step indices must equal those
  of the JAX engine run by run, so it follows the arithmetic of the spec operation
  by operation;
* as the benchmark baseline: it is vectorised over runs with a single Python loop
  over steps, preallocated buffers and in-place ufuncs.

Internally the state is stored leg-major, ``(L, runs)``, so that every leg's row is
contiguous and the full state can be processed by one ufunc call on a flat view.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, DTypeLike

__all__ = ["pair_inputs", "run"]

_TWO_PI = 2.0 * np.pi


def _per_run_leg(value: ArrayLike, runs: int, legs: int, dtype: np.dtype, name: str) -> np.ndarray:
    """Broadcast a scalar, ``(runs,)`` or ``(runs, L)`` value to ``(L, runs)``."""
    arr = np.asarray(value, dtype=dtype)
    if arr.ndim == 0:
        arr = np.broadcast_to(arr, (runs,))
    if arr.ndim == 1:
        if arr.shape[0] != runs:
            raise ValueError(f"{name} must have shape (runs,) = ({runs},), got {arr.shape}")
        return np.ascontiguousarray(np.broadcast_to(arr, (legs, runs)))
    if arr.shape != (runs, legs):
        raise ValueError(f"{name} must be a scalar, (runs,) or (runs, L), got {arr.shape}")
    return np.ascontiguousarray(arr.T)


def run(
    x0: ArrayLike,
    prot0: ArrayLike,
    dxp: ArrayLike,
    dxr: ArrayLike,
    alpha: ArrayLike,
    *,
    iaep: float = 1.0,
    ipep: float = -1.0,
    c: float = 0.1,
    n_transient: int,
    n_window: int,
    ref: int = 0,
    dtype: DTypeLike = np.float64,
    record_onsets: int = 0,
) -> dict[str, np.ndarray]:
    """Integrate coupled leg oscillators with explicit Euler; collect phase statistics.

    Implements ``docs/euler-spec.md`` exactly: for ``N = n_transient + n_window``
    steps the mechanisms, PEPs and switches are computed from the state at the start
    of the step, then every leg moves by ``dxp`` (protracting) or ``dxr``
    (retracting).

    Parameters
    ----------
    x0 : array_like, shape (runs, L)
        Initial leg positions.
    prot0 : array_like of bool, shape (runs, L)
        Initial flags, True = protracting.
    dxp : float or array_like, shape (runs,) or (runs, L)
        Protraction increment per step, ``vp * dt`` (precomputed by the caller).
    dxr : float or array_like, shape (runs,) or (runs, L)
        Retraction increment per step, ``vr * dt`` (negative).
    alpha : array_like, shape (runs, 3, L, L)
        Coupling strengths ``alpha[r, k, j, i]`` of mechanism ``k + 1`` from sender
        ``j`` to receiver ``i``.
    iaep, ipep, c : float, optional
        Intrinsic AEP, intrinsic PEP and the M2 window fraction.
    n_transient : int
        Number of transient steps (no statistics collected for cycles starting before).
    n_window : int
        Number of steps of the statistics window.
    ref : int, optional
        Reference leg; every other leg is "phased" against it.
    dtype : {np.float64, np.float32}, optional
        Float type of the state and of all arithmetic; float inputs are cast to it.
    record_onsets : int, optional
        ``K``; if positive, also return the step indices of the first ``K`` protraction
        onsets of every leg (whole run, transient included).

    Returns
    -------
    dict of str to ndarray
        With ``P = L - 1`` phased legs (all legs except ``ref``, in increasing order):

        - ``phase`` : (runs, P) float, circular mean relative phase in [0, 1), NaN
          if no defined cycle.
        - ``resultant`` : (runs, P) float, mean resultant length, NaN if no defined
          cycle.
        - ``cycles`` : (runs, P) int64, number of defined window cycles.
        - ``undefined`` : (runs, P) int64, window cycles with 0 or >= 2 onsets.
        - ``status`` : (runs, P) int64, 3 non-finite > 2 chatter > 1 never defined
          > 0 ok.
        - ``chatter`` : (runs,) int64, window onsets (any leg) with ``pep > iaep``.
        - ``onsets`` : (runs, L, K) int64, only if ``record_onsets > 0``; padded
          with -1.
        - ``x`` : (runs, L) float, final positions.
        - ``prot`` : (runs, L) bool, final flags.
    """
    dt = np.dtype(dtype)
    if dt not in (np.dtype(np.float32), np.dtype(np.float64)):
        raise ValueError(f"dtype must be float32 or float64, got {dt}")
    ftype = dt.type

    x_in = np.asarray(x0, dtype=dt)
    if x_in.ndim != 2:
        raise ValueError(f"x0 must have shape (runs, L), got {x_in.shape}")
    runs, legs = x_in.shape
    prot_in = np.asarray(prot0, dtype=bool)
    if prot_in.shape != (runs, legs):
        raise ValueError(f"prot0 must have shape {(runs, legs)}, got {prot_in.shape}")
    alpha_in = np.asarray(alpha, dtype=dt)
    if alpha_in.shape != (runs, 3, legs, legs):
        raise ValueError(f"alpha must have shape {(runs, 3, legs, legs)}, got {alpha_in.shape}")
    n_transient = int(n_transient)
    n_window = int(n_window)
    if n_transient < 0 or n_window < 0:
        raise ValueError("n_transient and n_window must be >= 0")
    if not 0 <= ref < legs:
        raise ValueError(f"ref must be in [0, {legs}), got {ref}")
    n_rec = int(record_onsets)
    n_steps = n_transient + n_window

    iaep_f = ftype(iaep)
    ipep_f = ftype(ipep)
    c_f = ftype(c)
    d_f = ftype(abs(iaep_f - ipep_f))
    m2_lo = (ftype(1.0) - c_f) * iaep_f  # (1 - c) * iaep

    # ---- leg-major state buffers (L, runs); flat views for whole-state ufuncs ----
    x = np.ascontiguousarray(x_in.T)
    prot = np.ascontiguousarray(prot_in.T)
    dxp_lm = _per_run_leg(dxp, runs, legs, dt, "dxp")
    dxr_lm = _per_run_leg(dxr, runs, legs, dt, "dxr")
    inc = np.where(prot, dxp_lm, dxr_lm)  # increment of the current flag, kept in sync
    pep = np.full((legs, runs), ipep_f, dtype=dt)
    x_f, prot_f, inc_f, pep_f = x.ravel(), prot.ravel(), inc.ravel(), pep.ravel()
    dxp_f, dxr_f = dxp_lm.ravel(), dxr_lm.ravel()
    t_ret = np.empty(legs * runs, dtype=bool)
    t_pro = np.empty(legs * runs, dtype=bool)

    # ---- coupling structure: nonzero (k, j, i) entries anywhere in the batch ----
    nonzero = np.any(alpha_in != 0, axis=0)  # (3, L, L)
    # terms[i] = [(k, j, alpha[:, k, j, i]) ...] in increasing k, then j
    terms: list[list[tuple[int, int, np.ndarray]]] = []
    for i in range(legs):
        terms.append(
            [
                (k, j, np.ascontiguousarray(alpha_in[:, k, j, i]))
                for k in range(3)
                for j in range(legs)
                if nonzero[k, j, i]
            ]
        )
    needed = {(k, j) for ti in terms for (k, j, _) in ti}
    m1_senders = sorted(j for k, j in needed if k == 0)
    m2_senders = sorted(j for k, j in needed if k == 1)
    m3_senders = sorted(j for k, j in needed if k == 2)
    m2 = {j: np.empty(runs, dtype=bool) for j in m2_senders}
    m3 = {j: np.empty(runs, dtype=dt) for j in m3_senders}
    m2_tmp = np.empty(runs, dtype=bool)
    term_buf = np.empty(runs, dtype=dt)
    coupled = [i for i in range(legs) if terms[i]]
    # for m1 the mechanism value is the (bool -> 0.0/1.0) protraction flag itself
    mech: dict[tuple[int, int], np.ndarray] = {}
    for j in m1_senders:
        mech[(0, j)] = prot[j]
    for j in m2_senders:
        mech[(1, j)] = m2[j]
    for j in m3_senders:
        mech[(2, j)] = m3[j]
    coupled_terms = [(pep[i], [(mech[(k, j)], a) for (k, j, a) in terms[i]]) for i in coupled]

    # ---- statistics buffers ----
    phased = [i for i in range(legs) if i != ref]
    n_ph = len(phased)
    bounds_q = np.arange(legs + 1, dtype=np.int64) * runs
    last_ref = np.full(runs, -1, dtype=np.int64)  # start step of the open window cycle
    cnt = np.zeros((n_ph, runs), dtype=np.int64)  # onsets of phased leg in open cycle
    mstep = np.zeros((n_ph, runs), dtype=np.int64)  # step of the last such onset
    s_cos = np.zeros((n_ph, runs), dtype=dt)
    s_sin = np.zeros((n_ph, runs), dtype=dt)
    cycles = np.zeros((n_ph, runs), dtype=np.int64)
    undefined = np.zeros((n_ph, runs), dtype=np.int64)
    chatter = np.zeros(runs, dtype=np.int64)
    two_pi = ftype(_TWO_PI)
    if n_rec > 0:
        onsets_f = np.full(legs * runs * n_rec, -1, dtype=np.int64)  # (L, runs, K) flat
        n_ons = np.zeros(legs * runs, dtype=np.int64)

    # ---- the step loop ----
    for n in range(n_steps):
        # 1. mechanisms of every needed sender (state at the start of step n)
        for j in m2_senders:
            xj, mj = x[j], m2[j]
            np.less_equal(m2_lo, xj, out=mj)
            np.less_equal(xj, iaep_f, out=m2_tmp)
            np.logical_and(mj, m2_tmp, out=mj)
            np.greater(mj, prot[j], out=mj)  # mj & ~prot[j]
        for j in m3_senders:
            mj = m3[j]
            np.subtract(iaep_f, x[j], out=mj)
            np.divide(mj, d_f, out=mj)
            np.copyto(mj, 0.0, where=prot[j])  # 0.0 where protracting
        # 2. PEPs: ipep + alpha * m, terms in increasing k then j
        for pep_i, tl in coupled_terms:
            m, a = tl[0]
            np.multiply(a, m, out=term_buf)
            np.add(ipep_f, term_buf, out=pep_i)
            for m, a in tl[1:]:
                np.multiply(a, m, out=term_buf)
                np.add(pep_i, term_buf, out=pep_i)
        # 3. switches
        np.greater_equal(x_f, iaep_f, out=t_ret)
        np.logical_and(t_ret, prot_f, out=t_ret)  # prot & (x >= iaep)
        np.less_equal(x_f, pep_f, out=t_pro)
        np.greater(t_pro, prot_f, out=t_pro)  # ~prot & (x <= pep)
        i_ret = np.flatnonzero(t_ret)
        i_pro = np.flatnonzero(t_pro)  # onsets, flat leg-major index, sorted by leg
        prot_f[i_ret] = False
        inc_f[i_ret] = dxr_f[i_ret]
        prot_f[i_pro] = True
        inc_f[i_pro] = dxp_f[i_pro]
        # 4. move with the new flags
        np.add(x_f, inc_f, out=x_f)

        if i_pro.size == 0:
            continue
        if n_rec > 0:
            k_on = n_ons[i_pro]
            keep = k_on < n_rec
            onsets_f[i_pro[keep] * n_rec + k_on[keep]] = n
            n_ons[i_pro] += 1
        if n < n_transient:
            continue
        # chatter: onsets whose pep (of this step) exceeds iaep
        bad = pep_f[i_pro] > iaep_f
        if bad.any():
            np.add.at(chatter, i_pro[bad] % runs, 1)
        # phase statistics
        b = np.searchsorted(i_pro, bounds_q)
        rr = i_pro[b[ref] : b[ref + 1]] - ref * runs  # runs with a reference onset
        if rr.size:
            lr = last_ref[rr]
            op = lr >= 0
            ro = rr[op]
            if ro.size:
                lo = lr[op]
                den = (n - lo).astype(dt)
                for p in range(n_ph):
                    one = cnt[p, ro] == 1
                    rd = ro[one]
                    if rd.size:
                        phi = (mstep[p, rd] - lo[one]).astype(dt) / den[one]
                        ang = phi * two_pi
                        s_cos[p, rd] += np.cos(ang)
                        s_sin[p, rd] += np.sin(ang)
                        cycles[p, rd] += 1
                    undefined[p, ro[~one]] += 1
            last_ref[rr] = n
            cnt[:, rr] = 0
        for p, i in enumerate(phased):
            ii = i_pro[b[i] : b[i + 1]] - i * runs
            if ii.size:
                cnt[p, ii] += 1
                mstep[p, ii] = n

    # ---- final statistics ----
    x_out = np.ascontiguousarray(x.T)
    with np.errstate(invalid="ignore", divide="ignore"):
        defined = cycles > 0
        phase = np.arctan2(s_sin, s_cos) / two_pi
        phase = np.mod(phase, ftype(1.0))
        phase = np.where(phase >= 1, phase - ftype(1.0), phase)
        phase = np.where(defined, phase, np.nan).astype(dt)
        resultant = np.where(defined, np.hypot(s_cos, s_sin) / np.maximum(cycles, 1), np.nan)
        resultant = resultant.astype(dt)
    finite = np.all(np.isfinite(x_out), axis=1)  # (runs,)
    status = np.where(defined, 0, 1)
    status = np.where(chatter[None, :] > 0, 2, status)
    status = np.where(~finite[None, :], 3, status).astype(np.int64)

    out: dict[str, np.ndarray] = {
        "phase": np.ascontiguousarray(phase.T),
        "resultant": np.ascontiguousarray(resultant.T),
        "cycles": np.ascontiguousarray(cycles.T),
        "undefined": np.ascontiguousarray(undefined.T),
        "status": np.ascontiguousarray(status.T),
        "chatter": chatter,
        "x": x_out,
        "prot": np.ascontiguousarray(prot.T),
    }
    if n_rec > 0:
        out["onsets"] = np.ascontiguousarray(onsets_f.reshape(legs, runs, n_rec).transpose(1, 0, 2))
    return out


def pair_inputs(
    vbar: ArrayLike,
    alpha: ArrayLike,
    mechanism: int,
    x0_l2: ArrayLike,
    prot0_l2: ArrayLike,
    vp: float = 1.0,
    dt: float = 0.01,
    *,
    ipep: float = -1.0,
) -> dict[str, np.ndarray]:
    """Build :func:`run` inputs for a one-way coupled pair L1 -> L2.

    L1 (leg 0, the sender and reference) starts at ``(ipep, True)``; L2 (leg 1)
    starts at ``(x0_l2, prot0_l2)``. All arguments broadcast against each other to
    ``(runs,)``.

    Parameters
    ----------
    vbar : float or array_like, shape (runs,)
        Normalised walking speed ``-vr / vp``.
    alpha : float or array_like, shape (runs,)
        Coupling strength ``alpha[k - 1, 0, 1]`` of the chosen mechanism.
    mechanism : {1, 2, 3}
        Mechanism ``k``.
    x0_l2 : float or array_like, shape (runs,)
        Initial position of L2.
    prot0_l2 : bool or array_like of bool, shape (runs,)
        Initial flag of L2 (True = protracting).
    vp : float, optional
        Protraction velocity.
    dt : float, optional
        Euler step size.
    ipep : float, optional
        Intrinsic PEP, the initial position of L1.

    Returns
    -------
    dict of str to ndarray
        ``x0`` (runs, 2), ``prot0`` (runs, 2) bool, ``dxp`` (runs,), ``dxr`` (runs,) and
        ``alpha`` (runs, 3, 2, 2), all float64, ready for ``run(**inputs, ...)``.
    """
    if mechanism not in (1, 2, 3):
        raise ValueError(f"mechanism must be 1, 2 or 3, got {mechanism}")
    vb, al, x2, p2 = np.broadcast_arrays(
        np.atleast_1d(np.asarray(vbar, dtype=np.float64)),
        np.atleast_1d(np.asarray(alpha, dtype=np.float64)),
        np.atleast_1d(np.asarray(x0_l2, dtype=np.float64)),
        np.atleast_1d(np.asarray(prot0_l2, dtype=bool)),
    )
    if vb.ndim != 1:
        raise ValueError("inputs must broadcast to shape (runs,)")
    runs = vb.shape[0]
    vr = -vb * vp
    x0 = np.empty((runs, 2), dtype=np.float64)
    x0[:, 0] = ipep
    x0[:, 1] = x2
    prot0 = np.empty((runs, 2), dtype=bool)
    prot0[:, 0] = True
    prot0[:, 1] = p2
    a = np.zeros((runs, 3, 2, 2), dtype=np.float64)
    a[:, mechanism - 1, 0, 1] = al
    return {
        "x0": x0,
        "prot0": prot0,
        "dxp": np.full(runs, vp * dt, dtype=np.float64),
        "dxr": vr * dt,
        "alpha": a,
    }
