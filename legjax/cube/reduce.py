"""Circular statistics and densities on plain arrays (no labels: ``legjax.cube.io`` adds those).

Phases are fractions of a cycle, in [0, 1). The per-run circular mean is computed inside the
scan (``legjax.engine.simulate``); this module bins those means into asymptotic relative-phase
densities (paper Figs. 4-6: "the mean phi for each run was computed using circular statistics
and binned using a bin size of 0.0075") and assigns run statuses.
"""

from __future__ import annotations

import math

import numpy as np

STATUS = ("ok", "never_defined", "chatter", "non_finite")
OK, NEVER_DEFINED, CHATTER, NON_FINITE = range(4)


def bin_edges(bin_width: float) -> np.ndarray:
    """Edges ``k * bin_width`` for ``k = 0 .. ceil(1 / bin_width)``.

    The paper's 0.0075 does not tile [0, 1): 134 bins, the last one overhanging 1 (its edge is
    1.005). Kept as the paper did, so a density's support is the paper's.
    """
    n = math.ceil(round(1.0 / bin_width, 9))
    return np.arange(n + 1) * bin_width


def bin_centres(bin_width: float) -> np.ndarray:
    e = bin_edges(bin_width)
    return 0.5 * (e[:-1] + e[1:])


def circular_mean(phi: np.ndarray, axis: int = -1) -> tuple[np.ndarray, np.ndarray]:
    """Circular mean in [0, 1) and mean resultant length of phases ``phi`` along ``axis``.

    NaN entries are ignored; an all-NaN slice gives NaN.
    """
    ang = 2 * np.pi * np.asarray(phi, float)
    ok = ~np.isnan(ang)
    c = np.where(ok, np.cos(ang), 0).sum(axis)
    s = np.where(ok, np.sin(ang), 0).sum(axis)
    n = ok.sum(axis)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.mod(np.arctan2(s, c) / (2 * np.pi), 1.0)
        mean = np.where(mean >= 1.0, 0.0, mean)
        r = np.hypot(c, s) / n
    return np.where(n > 0, mean, np.nan), np.where(n > 0, r, np.nan)


def circ_distance(a, b) -> np.ndarray:
    """Signed shortest difference a - b on the unit circle, in [-1/2, 1/2)."""
    return np.mod(np.asarray(a) - np.asarray(b) + 0.5, 1.0) - 0.5


def density(phase: np.ndarray, bin_width: float) -> tuple[np.ndarray, np.ndarray]:
    """Histogram densities of ``phase (..., runs)`` over the last axis.

    Returns ``(density (..., bins), binned (...))``: each slice with at least one defined
    (non-NaN) phase is normalised so that ``sum(density) * bin_width = 1``; NaN phases (runs
    whose phase was never defined) are counted out of ``binned``, not binned; a slice with
    none binned is all NaN.
    """
    edges = bin_edges(bin_width)
    nb = len(edges) - 1
    phase = np.asarray(phase, float)
    ok = ~np.isnan(phase)
    idx = np.clip(np.floor(np.where(ok, phase, 0) / bin_width).astype(np.int64), 0, nb - 1)
    flat_idx = idx.reshape(-1, phase.shape[-1])
    flat_ok = ok.reshape(-1, phase.shape[-1])
    counts = np.zeros((flat_idx.shape[0], nb))
    rows = np.repeat(np.arange(flat_idx.shape[0]), phase.shape[-1]).reshape(flat_idx.shape)
    np.add.at(counts, (rows[flat_ok], flat_idx[flat_ok]), 1.0)
    binned = flat_ok.sum(-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        dens = counts / (binned[:, None] * bin_width)
    dens[binned == 0] = np.nan
    shape = phase.shape[:-1]
    return dens.reshape(*shape, nb), binned.reshape(shape)


def status(cycles: np.ndarray, chatter: np.ndarray, finite: np.ndarray) -> np.ndarray:
    """Per-run status code (index into ``STATUS``); later codes take precedence.

    cycles: (...,) defined cycles; chatter: (...,) chatter onsets in the window; finite:
    (...,) bool, final state finite.
    """
    s = np.where(cycles == 0, NEVER_DEFINED, OK)
    s = np.where(chatter > 0, CHATTER, s)
    return np.where(finite, s, NON_FINITE).astype(np.int8)


def clusters(phase: np.ndarray, tol: float, min_size: int = 1) -> np.ndarray:
    """Number of distinct clusters of per-run mean phases (multistability, Fig. 2).

    phase: (..., runs, legs) in [0, 1), NaN for undefined runs (left out). Two runs are
    linked when their phases differ by at most ``tol`` cycles on the circle in *every* leg
    (max norm on the torus); clusters are the connected components of that graph (single
    linkage, so a continuum of neutrally stable phases is one cluster, however wide).
    Components with fewer than ``min_size`` runs are not counted. Returns (...) int.
    """
    phase = np.asarray(phase, float)
    flat = phase.reshape(-1, *phase.shape[-2:])
    out = np.zeros(len(flat), np.int64)
    for s, ph in enumerate(flat):
        ph = ph[~np.isnan(ph).any(axis=1)]
        if not len(ph):
            continue
        d = np.abs(circ_distance(ph[:, None, :], ph[None, :, :])).max(axis=-1)
        label = np.full(len(ph), -1)
        for seed in range(len(ph)):
            if label[seed] >= 0:
                continue
            label[seed], stack = seed, [seed]
            while stack:
                new = np.flatnonzero((d[stack] <= tol).any(axis=0) & (label < 0))
                label[new] = seed
                stack = list(new)
        out[s] = int((np.bincount(label) >= min_size).sum())
    return out.reshape(phase.shape[:-2])
