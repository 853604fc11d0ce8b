"""Gait view (legjax.plot.gait): one run's protraction intervals and duty factors, and its plot."""

import jax
import numpy as np
import pytest

from legjax import config
from legjax.engine import simulate
from legjax.network import HEXAPOD_LEGS
from legjax.plot import gait

INTEGRATE = {"transient": 30.0, "window": 60.0}


def _uncoupled():
    couplings = [{"mechanism": 1, "from": "A", "to": "B", "alpha": 0.0}]
    return config.from_dict({
        "network": {"preset": "custom", "legs": ["A", "B"], "couplings": couplings},
        "sweep": {"vbar": [0.5], "ic": {"num": 3}},
        "integrate": INTEGRATE,
    })  # fmt: skip


def _hexapod(vbar=0.5):
    return config.from_dict({"network": {"preset": "hexapod"},
                             "sweep": {"vbar": [vbar], "ic": {"num": 3}},
                             "integrate": INTEGRATE})  # fmt: skip


def _pair(vbar=0.5):
    return config.from_dict({"sweep": {"vbar": [vbar], "alpha": [-0.6], "ic": {"num": 5}},
                             "integrate": INTEGRATE})  # fmt: skip


def _plain_euler(x, prot, vbar, cfg, n):
    """Eq. 1 for one uncoupled leg in plain Python floats (the spec's step: switch on the
    state at the step's start, then move): the flag each step moves with, (n,) bool."""
    dxp, dxr = cfg.vp * cfg.dt, (-vbar * cfg.vp) * cfg.dt
    flags = np.empty(n, bool)
    for k in range(n):
        if prot and x >= cfg.iaep:
            prot = False
        elif not prot and x <= cfg.ipep:
            prot = True
        flags[k] = prot
        x += dxp if prot else dxr
    return flags


def _duty_whole_cycles(flags):
    """Stance (retracting) fraction over the whole cycles between the first and the last
    protraction onset of a flag sequence."""
    on = np.flatnonzero(flags[1:] & ~flags[:-1]) + 1
    seg = flags[on[0] : on[-1]]
    return 1 - seg.mean()


@pytest.mark.parametrize("vbar", [0.75, 1.0])
def test_uncoupled_duty_factor_and_swing_length(vbar):
    """The shown flags equal a plain-Python Euler integration of each uncoupled leg from the
    network's initial state (independent code), step by step; the stated duty factor
    ``duty_factor`` agrees with the stance fraction of that integration over its whole cycles
    (30 periods): Euler overshoots a threshold by less than one step of the leg's velocity,
    which costs up to dxp/|dxr| = 1/vbar extra retraction steps and vbar extra protraction
    steps per cycle, so within 2 dt/period (and a swing within one step of D/vp) for
    1/2 < vbar <= 1. Catches a wrong formula, a wrong speed or a shifted window."""
    cfg = _uncoupled()
    period = cfg.D / cfg.vp + cfg.D / (vbar * cfg.vp)
    x0, prot0 = cfg.network.initial_states(cfg.ipep, cfg.iaep)
    for ic in range(cfg.network.n_ic):
        d = gait.gait_data(cfg, vbar, ic=ic)
        assert d.legs == ("A", "B")
        assert d.t_start == pytest.approx(cfg.transient)
        assert d.t_end - d.t_start == pytest.approx(5 * period, abs=cfg.dt)
        n_long = d.n_start + int(30 * period / cfg.dt)
        for leg in range(2):
            plain = _plain_euler(float(x0[ic, leg]), bool(prot0[ic, leg]), vbar, cfg, n_long)
            np.testing.assert_array_equal(d.protracting[leg],
                                          plain[d.n_start : d.n_start + d.n_steps])  # fmt: skip
            assert abs(d.duty_factor - _duty_whole_cycles(plain)) <= 2 * cfg.dt / period
        assert np.all(np.abs(d.measured - d.duty_factor) <= 2 * cfg.dt / period)
        for iv in d.intervals:
            full = iv[(iv[:, 0] > d.t_start) & (iv[:, 1] < d.t_end)]
            assert len(full) >= 4  # five periods shown: at least four whole swings
            swing = full[:, 1] - full[:, 0]
            assert np.all(np.abs(swing - cfg.D / cfg.vp) <= cfg.dt * (1 + 1e-6))


def _row(tree, row):
    return jax.tree_util.tree_map(lambda a: np.asarray(a)[row : row + 1], tree)


@pytest.mark.parametrize("kind", ["hexapod", "pair"])
def test_onsets_match_onset_steps(kind):
    vbar = 0.5
    if kind == "hexapod":
        cfg, ic = _hexapod(vbar), 2
        state, params, _ = simulate.network_grid(cfg)
        row = ic  # (alpha, vbar, ic) with one alpha and one vbar
    else:
        cfg = _pair(vbar)
        ic = len(cfg.x0) + 3  # second start family, L2 at x0[3]
        state, params, (_, n_alpha, _, n_x0) = simulate.pair_grid(cfg)
        row = (1 * n_alpha + 0) * n_x0 + 3
    d = gait.gait_data(cfg, vbar, ic=ic, t_start=20.0, duration=15.0)
    end = d.n_start + d.n_steps
    steps = simulate.onset_steps(_row(state, row), _row(params, row), end, 64)[0]
    assert len(d.onsets) == len(d.legs) == steps.shape[0]
    for leg, (on, iv) in enumerate(zip(d.onsets, d.intervals, strict=True)):
        s = steps[leg]
        assert s.max() < end and np.sum(s >= 0) < 64  # every onset was recorded
        expected = s[s >= d.n_start] * cfg.dt
        assert len(expected) > 0
        np.testing.assert_array_equal(on, expected)
        # Every interval starts at an onset, except one cut at t_start.
        starts = iv[:, 0]
        cut = starts[:1] if len(starts) and starts[0] == d.t_start and d.t_start not in on else []
        np.testing.assert_array_equal(starts[len(cut) :], on)
        # The intervals cover exactly the protracting steps.
        t = (d.n_start + np.arange(d.n_steps)) * cfg.dt
        inside = np.any((t[:, None] >= iv[:, 0]) & (t[:, None] < iv[:, 1]), axis=1)
        np.testing.assert_array_equal(inside, d.protracting[leg])


def test_hexapod_plot(tmp_path):
    cfg = _hexapod()
    d = gait.gait_data(cfg, 0.5, ic=1)
    assert d.legs == HEXAPOD_LEGS
    assert d.measured.shape == (6,) and np.all((d.measured > 0) & (d.measured < 1))
    out = gait.plot_gait(d, tmp_path / "sub" / "gait.png")
    assert out == tmp_path / "sub" / "gait.png"
    assert out.stat().st_size > 1000 and out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    other = gait.gait(cfg, 0.8, tmp_path / "g2.png", ic=0, duration=10.0)
    assert other.read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"ic": 3}, "ic = 3 is out of range"),
        ({"ic": -1}, "ic = -1 is out of range"),
        ({"alpha_index": 1}, "alpha_index = 1 is out of range"),
        ({"vbar": 0.0}, "vbar must be"),
        ({"vbar": -0.5}, "vbar must be"),
        ({"duration": 0.0}, "duration must be"),
        ({"t_start": -1.0}, "t_start must be"),
    ],
)
def test_bad_arguments(kw, match):
    cfg = _hexapod()
    vbar = kw.pop("vbar", 0.5)
    with pytest.raises(ValueError, match=match) as err:
        gait.gait_data(cfg, vbar, **kw)
    assert "\n" not in str(err.value)


def test_pair_bad_ic():
    cfg = _pair()
    with pytest.raises(ValueError, match="ic = 10 is out of range"):
        gait.gait_data(cfg, 0.5, ic=2 * len(cfg.x0))
