"""The Euler drift criterion (``legjax.cube.drift``, docs/numerics.md "Euler drift") against
measured drift on a cheap subset of speeds; the full measurement on 2053 speeds is recorded in
docs/numerics.md, measured by ``python experiments/euler_drift.py``."""

from fractions import Fraction as F
from pathlib import Path

import numpy as np
import pytest
from conftest import BIN, small_cfg

import legjax
from legjax import config, theory
from legjax.cube import compare, drift, reduce
from legjax.engine import simulate

FIG4B = Path(__file__).resolve().parents[1] / "configs" / "fig4b.toml"


def _plain_sender(v, dt=0.01, steps=15000):
    """The uncoupled sender by eq. 1 in plain Python floats (the independent count): onset
    steps and the length of every protraction."""
    x, prot, dxp, dxr = -1.0, True, dt, (-v * 1.0) * dt
    onsets, prot_len = [0], []
    for k in range(steps):
        if prot and x >= 1.0:
            prot = False
            prot_len.append(k - onsets[-1])
        elif not prot and x <= -1.0:
            prot = True
            onsets.append(k)
        x = x + (dxp if prot else dxr)
    return np.array(onsets), np.array(prot_len)


def _exact_theory(cfg, vbars):
    """Binned p* per speed in rational arithmetic (Fraction of each float input), so that no
    float decision of the theory enters the observed W1."""
    g = dict(iaep=F(cfg.iaep), ipep=F(cfg.ipep), c=F(cfg.c), vp=F(cfg.vp))
    a, s = F(cfg.alpha[0]), cfg.starts[0]
    return np.stack([theory.asymptotic(cfg.mechanism, F(v), a, s, **g).density()
                     .binned(cfg.bin_width) for v in vbars])  # fmt: skip


@pytest.mark.parametrize("v", [1.0, 0.5, 0.8, 200 / 499, 200 / 875, 0.43, 0.67])
def test_each_landing_advances_the_receiver_by_one_step_in_n_plus_one(v):
    """Eq. (D1): a landing (a protraction of n = 200 steps instead of 201) is counted from the
    periods alone, and the sender's lead over a free receiver after its last onset is H/201
    cycles to within one step (1/P_g). The count of n-step protractions comes from a plain
    Python run of eq. 1. Catches a wrong generic period P_g = 201 (1 + 1/vbar) or a landing
    test that misses or invents landings."""
    onsets, prot_len = _plain_sender(v)
    adv = drift.sender_advance([v], 0.01, 5000, 10000)
    closed = len(onsets) - 1  # protractions that ended before the last onset
    h = int(np.sum(prot_len[1:closed] == 200))  # the first one, from IPEP, is common to all
    assert adv.landings[0] == h
    assert abs(adv.final[0] - h / 201) < 1 / adv.period[0]


def test_criterion_predicts_which_speeds_drift_on_a_cheap_subset():
    """(D3) against the measured Fig. 4B protocol (dt = 0.01, 200 starts, 50 s + 100 s; W1 to the
    theory in rationals > one bin = "drifts") on 12 speeds: every speed of a seeded sample of
    300 whole-step speeds (200/vbar = N) and 50 uniform ones whose sender phase advance |S|
    exceeds a quarter bin (the only ones that can drift: W1(p*, p*(. - S)) <= |S|), up to 8,
    and 4 of the others. Every certain prediction must hold (where the O(dt) bias cannot flip
    it). Catches a criterion that calls a drifting speed safe or a safe one drifting, and a
    shift that is not the drift's size (the measured W1 lies above W1(p*, p*(. - S)) by the
    bias only)."""
    rng = np.random.default_rng(2026)
    cand = np.concatenate([200 / rng.choice(np.arange(200, 2001), 300, replace=False),
                           rng.uniform(0.1, 1, 50)])  # fmt: skip
    s = drift.sender_advance(cand, 0.01, 5000, 10000).shift
    big, small = cand[np.abs(s) > BIN / 4], cand[np.abs(s) <= BIN / 4]
    v = np.sort(np.concatenate([big[:8], small[:4]]))
    assert len(big) >= 4
    cfg = config.load(FIG4B, [f"sweep.vbar={v.tolist()}"])
    dens = _exact_theory(cfg, v)
    pred = drift.predict_drift(v, dens, dt=cfg.dt, n_transient=cfg.n_transient,
                               n_window=cfg.n_window, bin_width=cfg.bin_width)  # fmt: skip
    w1 = compare.circular_w1(legjax.run_sweep(cfg)["density"].values[0, 0], dens, BIN)
    sure = pred.certain
    assert (pred.drifts & sure).any() and (~pred.drifts & sure).any()
    np.testing.assert_array_equal(pred.drifts[sure], w1[sure] > BIN, err_msg=f"{v} {w1}")
    # the O(dt) bias (< 1/201) plus the finite window's distance of the exact engine (< 0.002)
    assert np.all(w1 >= pred.w1 - 0.001) and np.all(w1 <= pred.w1 + 1 / 201 + 0.002), w1


def test_float32_and_float64_part_where_only_one_precision_lands():
    """The criterion per precision: at whole-step speeds where the float64 sender lands (S above
    a bin) and the float32 one does not (|S| below a quarter bin), the two precisions of the
    same runs differ by more than a bin for most runs (M1, alpha1 = -0.6); where neither lands
    they agree (tests/engine/test_precision.py). Catches a criterion blind to the dtype."""
    cand = 200 / np.arange(200, 2001, 7)
    s64 = drift.sender_advance(cand, 0.01, 3000, 6000).shift
    s32 = drift.sender_advance(cand, 0.01, 3000, 6000, dtype=np.float32).shift
    v = cand[(s64 > BIN) & (np.abs(s32) < BIN / 4)][:3]
    assert len(v) == 3
    res = {}
    for dtype in ("float64", "float32"):
        cfg = small_cfg(
            sweep={"vbar": v.tolist(), "alpha": [-0.6], "ic": {"num": 12}},
            integrate={"dtype": dtype, "dt": 0.01, "transient": 30.0, "window": 60.0},
        )
        state, params, _ = simulate.pair_grid(cfg)
        out = simulate.run_chunks(state, params, n_transient=cfg.n_transient,
                                  n_window=cfg.n_window, chunk_size=4096)  # fmt: skip
        res[dtype] = out["phase"].astype(float)
    d = np.abs(reduce.circ_distance(res["float32"], res["float64"]))
    assert np.mean(d > BIN) > 0.5, d


def test_sender_advance_rejects_what_the_derivation_does_not_cover():
    """(D1) needs D / (v_p dt) whole (one protraction step covers any undershoot) and
    0 < vbar <= 1; anything else must fail loudly rather than predict from a wrong P_g."""
    with pytest.raises(ValueError, match="whole number"):
        drift.sender_advance([0.5], 0.0093, 100, 100)
    with pytest.raises(ValueError, match="vbar"):
        drift.sender_advance([1.5], 0.01, 100, 100)
