"""Independent, vectorised numpy implementation of ``docs/euler-spec.md``.

This module is deliberately self-contained (no jax, no other ``legjax`` module).
It is used

* as a test oracle: in float64 its protraction-onset step indices must equal those
  of the JAX engine run by run, so it follows the arithmetic of the spec operation
  by operation;
* as the benchmark baseline: it is vectorised over runs with a single Python loop
  over steps, preallocated buffers and in-place ufuncs.

It builds its own inputs from a config's numbers (``pair_inputs``, ``pair_grid_inputs``,
``network_inputs``: speeds, couplings, the seeded initial states), so that a bug in the JAX
side's grid building (``simulate.pair_grid`` / ``network_grid``, ``legjax.network``) shows up
as a mismatch instead of being fed to both sides. ``run`` is the spec's four steps
(``_mechanisms``, ``_peps``, ``_switch_and_move``) and its streaming statistics
(``_chatter``, ``_phase_step``, ``_results``).

Internally the state is stored leg-major, ``(L, runs)``, so that every leg's row is
contiguous and the full state can be processed by one ufunc call on a flat view.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, DTypeLike

__all__ = ["network_inputs", "pair_grid_inputs", "pair_inputs", "run"]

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
    x_in, prot_in, alpha_in = _checked(x0, prot0, alpha, dt, n_transient, n_window, ref)
    runs, legs = x_in.shape
    g = _Geometry.of(dt.type, iaep, ipep, c)
    n_transient, n_window = int(n_transient), int(n_window)

    # leg-major state buffers (L, runs); flat views (``ravel``) for whole-state ufuncs
    x = np.ascontiguousarray(x_in.T)
    prot = np.ascontiguousarray(prot_in.T)
    dxp_lm = _per_run_leg(dxp, runs, legs, dt, "dxp")
    dxr_lm = _per_run_leg(dxr, runs, legs, dt, "dxr")
    inc = np.where(prot, dxp_lm, dxr_lm)  # increment of the current flag, kept in sync
    pep = np.full((legs, runs), g.ipep, dtype=dt)
    coupling = _coupling(alpha_in, x, prot, pep)
    stats = _Stats.empty(legs, runs, ref, dt)
    rec = _Onsets.empty(legs, runs, int(record_onsets))
    switch = [np.empty(legs * runs, bool) for _ in range(2)]
    flat = _Flat(*(a.ravel() for a in (x, prot, inc, pep, dxp_lm, dxr_lm)), *switch)

    for n in range(n_transient + n_window):
        _mechanisms(coupling, x, prot, g)
        _peps(coupling, g)
        i_pro = _switch_and_move(flat, g)
        if i_pro.size == 0:
            continue
        rec.add(i_pro, n)
        if n >= n_transient:
            _chatter(stats, i_pro, flat.pep, g.iaep, runs)
            _phase_step(stats, i_pro, n, runs)
    return _results(stats, x, prot, rec, dt)


class _Geometry(NamedTuple):
    """The spec's constants in the run's float type (``m2_lo = (1 - c) * iaep``, eq. 3)."""

    iaep: np.floating
    ipep: np.floating
    d: np.floating
    m2_lo: np.floating

    @classmethod
    def of(cls, ftype, iaep: float, ipep: float, c: float) -> _Geometry:
        iaep_f, ipep_f, c_f = ftype(iaep), ftype(ipep), ftype(c)
        return cls(iaep_f, ipep_f, ftype(abs(iaep_f - ipep_f)), (ftype(1.0) - c_f) * iaep_f)


def _checked(x0, prot0, alpha, dt, n_transient, n_window, ref):
    """``x0 (runs, L)``, ``prot0 (runs, L)`` bool and ``alpha (runs, 3, L, L)`` as arrays of
    the run's dtype, every shape and count validated (ValueError naming the argument)."""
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
    if int(n_transient) < 0 or int(n_window) < 0:
        raise ValueError("n_transient and n_window must be >= 0")
    if not 0 <= ref < legs:
        raise ValueError(f"ref must be in [0, {legs}), got {ref}")
    return x_in, prot_in, alpha_in


class _Coupling(NamedTuple):
    """The nonzero coupling terms and the buffers of the mechanisms they read.

    m2, m3: sender j -> (runs,) buffer of M2 (bool) / M3 (float) of leg j, refreshed each step.
    terms: (pep row of receiver i, [(mechanism buffer, alpha (runs,)), ...]) per coupled
    receiver, terms in increasing k, then j (the spec's summation order). M1's buffer is the
    sender's protraction flag row itself (bool -> 0.0 / 1.0 in the product).
    """

    m2: dict[int, np.ndarray]
    m3: dict[int, np.ndarray]
    terms: list[tuple[np.ndarray, list[tuple[np.ndarray, np.ndarray]]]]
    m2_tmp: np.ndarray
    term_buf: np.ndarray


def _coupling(alpha_in: np.ndarray, x: np.ndarray, prot: np.ndarray, pep: np.ndarray) -> _Coupling:
    """Only entries nonzero somewhere in the batch are evaluated (a pair has one)."""
    legs, runs = x.shape
    nonzero = np.any(alpha_in != 0, axis=0)  # (3, L, L)
    entries = [
        [(k, j) for k in range(3) for j in range(legs) if nonzero[k, j, i]] for i in range(legs)
    ]
    needed = {kj for e in entries for kj in e}
    m2 = {j: np.empty(runs, dtype=bool) for k, j in sorted(needed) if k == 1}
    m3 = {j: np.empty(runs, dtype=x.dtype) for k, j in sorted(needed) if k == 2}
    buf = {(0, j): prot[j] for k, j in needed if k == 0}
    buf.update({(1, j): m for j, m in m2.items()})
    buf.update({(2, j): m for j, m in m3.items()})
    terms = [
        (pep[i], [(buf[(k, j)], np.ascontiguousarray(alpha_in[:, k, j, i])) for k, j in e])
        for i, e in enumerate(entries)
        if e
    ]
    return _Coupling(m2, m3, terms, np.empty(runs, dtype=bool), np.empty(runs, dtype=x.dtype))


def _mechanisms(cp: _Coupling, x: np.ndarray, prot: np.ndarray, g: _Geometry) -> None:
    """Step 1 of the spec: M2 and M3 of every needed sender, from the state at the step's
    start (M1 is the flag row itself)."""
    for j, mj in cp.m2.items():
        xj = x[j]
        np.less_equal(g.m2_lo, xj, out=mj)
        np.less_equal(xj, g.iaep, out=cp.m2_tmp)
        np.logical_and(mj, cp.m2_tmp, out=mj)
        np.greater(mj, prot[j], out=mj)  # mj & ~prot[j]
    for j, mj in cp.m3.items():
        np.subtract(g.iaep, x[j], out=mj)
        np.divide(mj, g.d, out=mj)
        np.copyto(mj, 0.0, where=prot[j])  # 0.0 where protracting


def _peps(cp: _Coupling, g: _Geometry) -> None:
    """Step 2 (eq. 5): ``pep = ipep + alpha * m``, added left to right in the spec's order."""
    buf = cp.term_buf
    for pep_i, tl in cp.terms:
        m, a = tl[0]
        np.multiply(a, m, out=buf)
        np.add(g.ipep, buf, out=pep_i)
        for m, a in tl[1:]:
            np.multiply(a, m, out=buf)
            np.add(pep_i, buf, out=pep_i)


class _Flat(NamedTuple):
    """Flat leg-major views ``(L * runs,)`` of the state buffers, and two switch buffers."""

    x: np.ndarray
    prot: np.ndarray
    inc: np.ndarray
    pep: np.ndarray
    dxp: np.ndarray
    dxr: np.ndarray
    t_ret: np.ndarray
    t_pro: np.ndarray


def _switch_and_move(f: _Flat, g: _Geometry) -> np.ndarray:
    """Steps 3 and 4 (eq. 1): switch, then move with the new flags (in place, preallocated:
    this loop is the benchmark baseline). Returns the flat indices ``leg * runs + run`` of the
    step's protraction onsets, sorted (so grouped by leg)."""
    np.greater_equal(f.x, g.iaep, out=f.t_ret)
    np.logical_and(f.t_ret, f.prot, out=f.t_ret)  # prot & (x >= iaep)
    np.less_equal(f.x, f.pep, out=f.t_pro)
    np.greater(f.t_pro, f.prot, out=f.t_pro)  # ~prot & (x <= pep)
    i_ret = np.flatnonzero(f.t_ret)
    i_pro = np.flatnonzero(f.t_pro)
    f.prot[i_ret] = False
    f.inc[i_ret] = f.dxr[i_ret]
    f.prot[i_pro] = True
    f.inc[i_pro] = f.dxp[i_pro]
    np.add(f.x, f.inc, out=f.x)
    return i_pro


class _Onsets(NamedTuple):
    """The first ``k`` onset steps of every leg (flat ``(L, runs, k)``, -1 padded)."""

    steps: np.ndarray
    count: np.ndarray
    k: int

    @classmethod
    def empty(cls, legs: int, runs: int, k: int) -> _Onsets:
        return cls(np.full(legs * runs * k, -1, np.int64), np.zeros(legs * runs, np.int64), k)

    def add(self, i_pro: np.ndarray, n: int) -> None:
        if self.k == 0:
            return
        k_on = self.count[i_pro]
        keep = k_on < self.k
        self.steps[i_pro[keep] * self.k + k_on[keep]] = n
        self.count[i_pro] += 1


class _Stats(NamedTuple):
    """Streaming phase statistics (spec, "Streaming phase statistics"), phased-leg-major.

    last_ref (runs,): start step of the open reference cycle, -1 before the first onset.
    cnt, mstep (P, runs): onsets of each phased leg in the open cycle and the step of the last.
    s_cos, s_sin, cycles, undefined (P, runs): the sums; chatter (runs,).
    """

    ref: int
    phased: list[int]
    last_ref: np.ndarray
    cnt: np.ndarray
    mstep: np.ndarray
    s_cos: np.ndarray
    s_sin: np.ndarray
    cycles: np.ndarray
    undefined: np.ndarray
    chatter: np.ndarray
    bounds: np.ndarray

    @classmethod
    def empty(cls, legs: int, runs: int, ref: int, dt: np.dtype) -> _Stats:
        phased = [i for i in range(legs) if i != ref]
        P = len(phased)
        ints = [np.zeros((P, runs), np.int64) for _ in range(2)]
        sums = [np.zeros((P, runs), dt) for _ in range(2)]
        counts = [np.zeros((P, runs), np.int64) for _ in range(2)]
        bounds = np.arange(legs + 1, dtype=np.int64) * runs  # of each leg's flat indices
        last = np.full(runs, -1, np.int64)
        return cls(ref, phased, last, *ints, *sums, *counts, np.zeros(runs, np.int64), bounds)


def _chatter(st: _Stats, i_pro: np.ndarray, pep_f: np.ndarray, iaep, runs: int) -> None:
    """Window onsets whose PEP (of this step) exceeds the IAEP, counted per run."""
    bad = pep_f[i_pro] > iaep
    if bad.any():
        np.add.at(st.chatter, i_pro[bad] % runs, 1)


def _phase_step(st: _Stats, i_pro: np.ndarray, n: int, runs: int) -> None:
    """A reference onset at step n closes the open cycle (its phase, if defined, goes into the
    sums) and opens the next; then the phased legs' onsets of step n join the new cycle."""
    b = np.searchsorted(i_pro, st.bounds)
    ref = st.ref
    rr = i_pro[b[ref] : b[ref + 1]] - ref * runs  # runs with a reference onset
    if rr.size:
        lr = st.last_ref[rr]
        ro, lo = rr[lr >= 0], lr[lr >= 0]
        if ro.size:
            two_pi = st.s_cos.dtype.type(_TWO_PI)
            den = (n - lo).astype(st.s_cos.dtype)
            for p in range(len(st.phased)):
                one = st.cnt[p, ro] == 1
                rd = ro[one]
                if rd.size:
                    ang = (st.mstep[p, rd] - lo[one]).astype(st.s_cos.dtype) / den[one] * two_pi
                    st.s_cos[p, rd] += np.cos(ang)
                    st.s_sin[p, rd] += np.sin(ang)
                    st.cycles[p, rd] += 1
                st.undefined[p, ro[~one]] += 1
        st.last_ref[rr] = n
        st.cnt[:, rr] = 0
    for p, i in enumerate(st.phased):
        ii = i_pro[b[i] : b[i + 1]] - i * runs
        if ii.size:
            st.cnt[p, ii] += 1
            st.mstep[p, ii] = n


def _results(st: _Stats, x, prot, rec: _Onsets, dt: np.dtype) -> dict[str, np.ndarray]:
    """The documented outputs of ``run``, run-major."""
    ftype = dt.type
    two_pi = ftype(_TWO_PI)
    x_out = np.ascontiguousarray(x.T)
    with np.errstate(invalid="ignore", divide="ignore"):
        defined = st.cycles > 0
        phase = np.mod(np.arctan2(st.s_sin, st.s_cos) / two_pi, ftype(1.0))
        phase = np.where(phase >= 1, phase - ftype(1.0), phase)
        phase = np.where(defined, phase, np.nan).astype(dt)
        resultant = np.hypot(st.s_cos, st.s_sin) / np.maximum(st.cycles, 1)
        resultant = np.where(defined, resultant, np.nan).astype(dt)
    finite = np.all(np.isfinite(x_out), axis=1)  # (runs,)
    status = np.where(defined, 0, 1)
    status = np.where(st.chatter[None, :] > 0, 2, status)
    status = np.where(~finite[None, :], 3, status).astype(np.int64)
    out = {
        "phase": phase.T, "resultant": resultant.T, "cycles": st.cycles.T,
        "undefined": st.undefined.T, "status": status.T, "chatter": st.chatter, "x": x_out,
        "prot": prot.T,
    }  # fmt: skip
    out = {k: np.ascontiguousarray(v) for k, v in out.items()}
    if rec.k > 0:
        legs, runs = x.shape
        out["onsets"] = np.ascontiguousarray(
            rec.steps.reshape(legs, runs, rec.k).transpose(1, 0, 2)
        )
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


def pair_grid_inputs(
    starts: list[str] | tuple[str, ...],
    alpha: ArrayLike,
    vbar: ArrayLike,
    x0_l2: ArrayLike,
    mechanism: int,
    vp: float = 1.0,
    dt: float = 0.01,
    *,
    ipep: float = -1.0,
) -> dict[str, np.ndarray]:
    """:func:`pair_inputs` of a pair sweep: every run of the grid ``start x alpha x vbar x
    x0``, in C order over ``(start, alpha, vbar, ic)`` (the order of a cube's axes).

    starts: "retraction" / "protraction" (L2's initial flag); alpha, vbar, x0_l2: 1-d.
    Returns ``pair_inputs``'s dict with ``len(starts) * len(alpha) * len(vbar) * len(x0_l2)``
    runs.
    """
    for s in starts:
        if s not in ("retraction", "protraction"):
            raise ValueError(f"start must be 'retraction' or 'protraction', got {s!r}")
    prot2, al, vb, x2 = np.meshgrid(
        np.array([s == "protraction" for s in starts], bool),
        np.asarray(alpha, np.float64), np.asarray(vbar, np.float64),
        np.asarray(x0_l2, np.float64), indexing="ij",
    )  # fmt: skip
    return pair_inputs(vb.ravel(), al.ravel(), mechanism, x2.ravel(), prot2.ravel(), vp, dt,
                       ipep=ipep)  # fmt: skip


def network_inputs(
    legs: list[str] | tuple[str, ...],
    couplings: list[dict],
    vbar: ArrayLike,
    scale: ArrayLike,
    *,
    n_ic: int,
    seed: int,
    reference: str,
    scaled: list[str] | tuple[str, ...] = ("all",),
    vp: float = 1.0,
    dt: float = 0.01,
    iaep: float = 1.0,
    ipep: float = -1.0,
) -> dict[str, np.ndarray | int]:
    """Build :func:`run` inputs for a leg network from its definition (the config's numbers),
    without ``legjax.network`` or ``legjax.engine.simulate``: runs in C order over
    ``(scale, vbar, ic)``.

    legs: leg names, in tensor order. couplings: entries ``{mechanism, from, to, alpha}`` with
    optional ``group``, ``variant`` ("paper", or "velocity" for M3 with ``vbar_ref``) as in
    ``[network]`` (mechanisms 1-3 only: the baseline has the paper's three PEP channels).
    vbar (V,): speeds. scale (A,): factors multiplying the entries of the ``scaled`` groups (an
    entry belongs to its ``group``, to ``m<k>`` for its mechanism and to ``all``): eq. 5's
    ``alpha`` per run; the velocity variant multiplies by ``vbar / vbar_ref`` after scaling.
    n_ic, seed: initial state ``i`` of every (scale, vbar) has each leg uniform in
    [ipep, iaep] and protracting with probability 1/2, drawn as ``default_rng([seed, i])
    .uniform(ipep, iaep, L)`` then ``.integers(0, 2, L)`` (the Fig. 2 protocol,
    ``docs/network.md``). reference: the leg every other is phased against.

    Returns ``x0 (runs, L)``, ``prot0 (runs, L)`` bool, ``dxp``, ``dxr (runs,)``,
    ``alpha (runs, 3, L, L)`` float64 and ``ref`` (int), ready for ``run(**inputs, ...)``.
    """
    legs = list(legs)
    L = len(legs)
    vb = np.atleast_1d(np.asarray(vbar, np.float64))
    sc = np.atleast_1d(np.asarray(scale, np.float64))
    tensor = np.zeros((len(sc), len(vb), 3, L, L))
    for e in couplings:
        k, variant = int(e["mechanism"]), e.get("variant", "paper")
        if k not in (1, 2, 3) or variant not in ("paper", "velocity"):
            raise ValueError(f"the baseline has M1-M3 (paper, M3 velocity) only, got {e}")
        groups = {e.get("group", ""), f"m{k}", "all"}
        a = e["alpha"] * np.where(groups & set(scaled), sc, 1.0)[:, None]  # (A, 1)
        if variant == "velocity":
            a = a * vb[None, :] / e.get("vbar_ref", 1.0)
        tensor[:, :, k - 1, legs.index(e["from"]), legs.index(e["to"])] += a
    x0 = np.empty((n_ic, L))
    prot0 = np.empty((n_ic, L), bool)
    for i in range(n_ic):
        rng = np.random.default_rng([seed, i])
        x0[i] = rng.uniform(ipep, iaep, L)
        prot0[i] = rng.integers(0, 2, L).astype(bool)
    outer = len(sc) * len(vb)  # (scale, vbar) pairs, each with every initial state
    vr = -np.repeat(np.tile(vb, len(sc)), n_ic) * vp
    return {
        "x0": np.tile(x0, (outer, 1)),
        "prot0": np.tile(prot0, (outer, 1)),
        "dxp": np.full(outer * n_ic, vp * dt),
        "dxr": vr * dt,
        "alpha": np.repeat(tensor.reshape(outer, 3, L, L), n_ic, axis=0),
        "ref": legs.index(reference),
    }
