"""Mechanism variants (issue 4, item 7): M2 by duration, M3 with a velocity-dependent gain,
mechanism 4 (targeting) on the AEP channel. Forms: ``legjax.network``'s docstring."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from legjax import config, sweep
from legjax.cube import reduce
from legjax.engine import model, simulate
from legjax.engine.model import CHANNELS, LegState


def two_legs(coupling: dict, vbar, *, dt=0.01, num=40, c=0.1, transient=50.0, window=100.0):
    return config.from_dict({
        "model": {"c": c},
        "network": {"preset": "custom", "legs": ["A", "B"], "reference": "A",
                    "couplings": [{"from": "A", "to": "B", **coupling}]},
        "sweep": {"vbar": list(vbar), "ic": {"num": num, "seed": 2}},
        "integrate": {"dt": dt, "transient": transient, "window": window},
    })  # fmt: skip


@pytest.mark.parametrize("vbar", [0.3, 0.6])
def test_m2_duration_matches_position_window_and_converges_with_dt(vbar):
    """With a constant AEP, M2 active for c IAEP / |v_r| after the sender's switch covers the
    same stretch of its retraction as the position window of eq. 3. Under Euler the two differ
    only by the sender's overshoot at the AEP (under one protraction step), so the asymptotic
    phases agree to O(dt), shrinking with dt."""
    worst = []
    for dt in (0.01, 0.0025):
        pos = two_legs({"mechanism": 2, "alpha": 0.25}, [vbar], dt=dt)
        dur = two_legs({"mechanism": 2, "alpha": 0.25, "variant": "duration",
                        "duration": 0.1 / vbar}, [vbar], dt=dt)  # fmt: skip
        assert dur.network.couplings[0].channel == CHANNELS.index("M2T")
        a, b = sweep.run_sweep(pos)["phase"].values, sweep.run_sweep(dur)["phase"].values
        worst.append(np.abs(reduce.circ_distance(a, b)).max())
    assert worst[0] < 0.01
    assert worst[1] < 0.5 * worst[0]


def _active_steps(cfg, channel_k):
    """Steps per sender retraction during which the A -> B mechanism output is 1."""
    state, p, _ = simulate.network_grid(cfg)
    p1 = jax.tree_util.tree_map(lambda a: a[0], p)
    s = LegState(jnp.asarray(state.x[0]), jnp.asarray(state.prot[0]),
                 None if state.t is None else jnp.asarray(state.t[0]))  # fmt: skip

    def body(c, _):
        out = model.mechanism_output(channel_k, c, p1, 0, 1)
        return model.step(c, p1)[0], (out, c.prot[0])

    out, prot = (np.asarray(a) for a in jax.lax.scan(body, s, None, length=6000)[1])
    return out[~prot].sum() / max(1, np.sum(prot[:-1] & ~prot[1:]))


def test_m2_duration_keeps_time_not_position():
    """The duration form is a window in time: its active steps per sender stance do not
    change with speed, while the position window of eq. 3 (c IAEP long) is crossed in
    c IAEP / (vbar v_p dt) steps, half as many at twice the speed."""
    dur = {"mechanism": 2, "alpha": 0.25, "variant": "duration", "duration": 0.1}
    pos = {"mechanism": 2, "alpha": 0.25}
    k_dur, k_pos = CHANNELS.index("M2T"), CHANNELS.index("M2")
    d = [_active_steps(two_legs(dur, [v], num=1), k_dur) for v in (0.4, 0.8)]
    q = [_active_steps(two_legs(pos, [v], num=1), k_pos) for v in (0.4, 0.8)]
    assert d[0] == d[1] == 10  # 0.1 / dt
    assert q[0] == pytest.approx(0.1 / 0.004, abs=1) and q[1] == pytest.approx(0.1 / 0.008, abs=1)


def test_duration_shorter_than_dt_is_rejected():
    with pytest.raises(config.ConfigError, match="shorter than"):
        two_legs({"mechanism": 2, "alpha": 0.25, "variant": "duration", "duration": 0.001}, [0.5])


def test_m3_velocity_gain_is_linear_in_speed_and_equals_m3_at_vbar_ref():
    vb = [0.25, 0.5, 1.0]
    vel = two_legs({"mechanism": 3, "alpha": 0.5, "variant": "velocity", "vbar_ref": 0.5}, vb)
    paper = two_legs({"mechanism": 3, "alpha": 0.5}, vb)
    for v in vb:
        np.testing.assert_allclose(vel.network.tensor(v), paper.network.tensor(v) * v / 0.5)
    a, b = sweep.run_sweep(vel), sweep.run_sweep(paper)
    np.testing.assert_array_equal(a["phase"].sel(vbar=0.5).values, b["phase"].sel(vbar=0.5).values)
    assert not np.allclose(a["phase"].sel(vbar=1.0).values, b["phase"].sel(vbar=1.0).values)


@pytest.mark.usefixtures("x64")  # calls the engine's jax building blocks directly
def test_m4_aep_channel_formula():
    """AEP_i = IAEP + alpha M4(x_j), M4 = (x_j - IAEP) / D while j retracts, 0 while it
    protracts; the PEP is untouched by M4."""
    cfg = two_legs({"mechanism": 4, "alpha": 2.0}, [0.5])
    _, p, _ = simulate.network_grid(cfg)
    p1 = jax.tree_util.tree_map(lambda a: a[0], p)
    for xa, prot_a, want in [(0.2, False, 0.2), (-0.6, False, -0.6), (0.2, True, 1.0)]:
        s = LegState(jnp.array([xa, 0.0]), jnp.array([prot_a, True]))
        assert float(model.aep(s, p1)[1]) == pytest.approx(want)
        assert float(model.pep(s, p1)[1]) == pytest.approx(-1.0)


@pytest.mark.usefixtures("x64")  # calls the engine's jax building blocks directly
def test_m4_targeting_ends_swing_at_the_standing_senders_position():
    """With alpha4 = D the receiver's swing ends (switch to retraction) as soon as it reaches
    the position of the sender while the sender stands (retracts): never more than one
    step of closing past it, and the receiver's stance starts there, not at the IAEP. (Runs
    then settle with B's swing ending just after A's: targeting pulls the pair in phase.)"""
    cfg = two_legs({"mechanism": 4, "alpha": 2.0}, [0.5], num=8)
    state, p, _ = simulate.network_grid(cfg)

    def one(s, q):
        def body(c, _):
            new, _, _ = model.step(c, q)
            return new, (c.x, c.prot, new.prot)

        return jax.lax.scan(body, s, None, length=4000)[1]

    x, prot, prot_next = (np.asarray(a) for a in jax.vmap(one)(state, p))
    to_ret = prot[..., 1] & ~prot_next[..., 1]  # (runs, steps): B switches to retraction
    # the sender stood in this step and the one before, and B was still behind it then
    stood = ~prot[:, 1:, 0] & ~prot[:, :-1, 0] & (x[:, :-1, 1] < x[:, :-1, 0])
    hit = to_ret[:, 1:] & stood
    assert hit.sum() > 20
    xb, xa = x[:, 1:, 1][hit], x[:, 1:, 0][hit]
    # closing speed v_p + |v_r|: one step brings B at most 0.01 + 0.005 past A
    assert np.all(xb >= xa) and np.all(xb - xa < 0.015 + 1e-12)
    assert np.sum(xb < 0.5) >= 3  # targeting really moves the AEP, far below the IAEP
