"""Gait view: the footfall (stepping-pattern) diagram of ONE run, as walking researchers draw
it: one row per leg, a black bar over every protraction (swing) interval, stance left blank.

The run is integrated with the same ``model.step`` as the sweeps (a jitted ``lax.scan`` that,
unlike ``legjax.engine.simulate``, stores the per-step protraction flag of the shown steps: memory
grows with the steps shown, fine for one run). The run is taken from the sweep grid the config
defines (``simulate.network_grid`` or, for the pair preset, ``simulate.pair_grid``) after
setting ``sweep.vbar`` to the one requested speed, so its initial state, coupling tensor and
step sizes are exactly those the sweep gives that run.

Time: step ``n`` advances the state from ``t = n dt`` to ``(n + 1) dt`` with the velocity of
the flag it sets, so a leg whose flag is set in steps ``n_on .. n_off - 1`` protracts over
``[n_on dt, n_off dt]``: ``n_on`` is the step ``model.step`` reports as its onset.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import warnings
from pathlib import Path

import jax
import numpy as np

from legjax import config as _config
from legjax.engine import simulate
from legjax.engine.backend import float64
from legjax.engine.model import LegState, StepParams, step

PAIR_LEGS = ("L1", "L2")
MAX_SHOWN_STEPS = 10**7  # steps a gait plot shows (1e5 time units at dt = 0.01); flags kept


@dataclasses.dataclass(frozen=True, eq=False)
class GaitData:
    """Protraction pattern of one run over the shown time ``[t_start, t_end]``.

    legs: leg names, in display order (top to bottom; the network's tensor order).
    preset, vbar, ic, alpha_index, alpha: which run (``alpha``: the pair's coupling strength
        or, for a network, the factor scaling its swept groups).
    dt, n_start, n_steps: shown steps ``n_start .. n_start + n_steps - 1``;
        ``t_start = n_start dt``, ``t_end = (n_start + n_steps) dt``.
    period: uncoupled period ``D / v_p + D / (vbar v_p)``.
    protracting: (legs, n_steps) bool, the protraction flag of every shown step.
    intervals: per leg, (k, 2) float array of protraction intervals ``(t_on, t_off)``, clipped
        to the shown time (an interval cut at ``t_start`` or ``t_end`` starts or ends there).
    onsets: per leg, float array of the protraction onset times inside ``[t_start, t_end)``.
    duty_factor: ``1 / (vbar + 1)``, the uncoupled fraction of a cycle spent in stance.
    measured: (legs,) float, fraction of the shown steps each leg spends retracting.
    """

    legs: tuple[str, ...]
    preset: str
    vbar: float
    ic: int
    alpha_index: int
    alpha: float
    dt: float
    n_start: int
    n_steps: int
    period: float
    protracting: np.ndarray
    intervals: tuple[np.ndarray, ...]
    onsets: tuple[np.ndarray, ...]
    duty_factor: float
    measured: np.ndarray

    @property
    def t_start(self) -> float:
        return self.n_start * self.dt

    @property
    def t_end(self) -> float:
        return (self.n_start + self.n_steps) * self.dt


def _check_index(name: str, value, n: int, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 0 <= value < n:
        raise ValueError(f"{name} = {value!r} is out of range: the config has {n} {what} "
                         f"(0..{n - 1})")  # fmt: skip
    return int(value)


def _positive(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    value = float(value)
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {value}")
    return value


def _at_speed(cfg: _config.Config, vbar: float, period: float) -> _config.Config:
    """``cfg`` with ``sweep.vbar = [vbar]``. Its transient and window are set to values that
    validate at any speed (the gait view integrates its own span; the grid does not read them)."""
    data = copy.deepcopy(cfg.data)
    data["sweep"]["vbar"] = [vbar]
    data["integrate"]["transient"] = 0.0
    data["integrate"]["window"] = max(cfg.window, cfg.dt * math.ceil(period / cfg.dt + 1))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # the pair's alpha-sign note, once is enough
        return _config.from_dict(data)


def _one_run(cfg: _config.Config, ic: int, alpha_index: int) -> tuple[LegState, StepParams]:
    """Row of the one-speed grid of ``cfg`` for (ic, alpha_index), without a run axis."""
    if cfg.network is None:
        state, params, (n_start, n_alpha, _, n_x0) = simulate.pair_grid(cfg)
        s, i = divmod(ic, n_x0)
        row = (s * n_alpha + alpha_index) * n_x0 + i
    else:
        state, params, (_, _, n_ic) = simulate.network_grid(cfg)
        row = alpha_index * n_ic + ic
    take = lambda a: np.asarray(a)[row]  # noqa: E731
    return jax.tree_util.tree_map(take, state), jax.tree_util.tree_map(take, params)


def _flags_impl(state: LegState, p: StepParams, n_skip: int, n_keep: int):
    def free(s, _):
        return step(s, p)[0], None

    state, _ = jax.lax.scan(free, state, None, length=n_skip)

    def record(s, _):
        s = step(s, p)[0]
        return s, s.prot

    _, flags = jax.lax.scan(record, state, None, length=n_keep)
    return state.prot, flags


_flags = jax.jit(_flags_impl, static_argnames=("n_skip", "n_keep"))


def _runs(flag_row: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(starts, ends) step offsets of the runs of True in ``flag_row`` (``ends`` exclusive)."""
    d = np.diff(np.concatenate([[0], flag_row.astype(np.int8), [0]]))
    return np.flatnonzero(d == 1), np.flatnonzero(d == -1)


@float64
def gait_data(
    cfg: _config.Config,
    vbar: float,
    *,
    ic: int = 0,
    alpha_index: int = 0,
    t_start: float | None = None,
    duration: float | None = None,
) -> GaitData:
    """Integrate one run of ``cfg`` at speed ``vbar`` and extract its protraction pattern.

    ic: for a network, the row of ``cfg.network.initial_states``; for the pair preset, the
        index into the flat (start, x0) grid (``ic = s * len(cfg.x0) + i``: start family
        ``cfg.starts[s]``, L2 at ``cfg.x0[i]``).
    alpha_index: index into ``cfg.alpha`` (the pair's alpha, or a network's group factor).
    t_start: first shown time (default ``cfg.transient``), rounded to a whole step.
    duration: shown time (default five uncoupled periods), rounded to whole steps.
    Raises ``ValueError`` for an index out of range, vbar <= 0, duration <= 0 or t_start < 0,
    a duration above ``MAX_SHOWN_STEPS`` steps, or t_start + duration above 2^31 steps.
    """
    vbar = _positive("vbar", vbar)
    n_ic = len(cfg.starts) * len(cfg.x0) if cfg.network is None else cfg.network.n_ic
    ic = _check_index("ic", ic, n_ic, "initial states")
    alpha_index = _check_index("alpha_index", alpha_index, len(cfg.alpha), "alpha values")
    period = cfg.D / cfg.vp + cfg.D / (vbar * cfg.vp)
    duration = 5 * period if duration is None else _positive("duration", duration)
    t_start = cfg.transient if t_start is None else t_start
    if isinstance(t_start, bool) or not (math.isfinite(float(t_start)) and t_start >= 0):
        raise ValueError(f"t_start must be a finite number >= 0, got {t_start!r}")
    n_start = int(round(float(t_start) / cfg.dt))
    n_steps = max(1, int(round(duration / cfg.dt)))
    if n_steps > MAX_SHOWN_STEPS:  # every shown step is kept (legs x n_steps flags)
        raise ValueError(f"duration = {duration:g} is {n_steps:,} steps of dt = {cfg.dt:g}, "
                         f"above the {MAX_SHOWN_STEPS:,} a gait plot keeps")  # fmt: skip
    if n_start + n_steps >= 2**31 - 1:  # as integrate.transient + window
        raise ValueError(f"t_start + duration = {t_start + duration:g} needs more than 2^31 "
                         f"steps of dt = {cfg.dt:g}")  # fmt: skip

    one = _at_speed(cfg, vbar, period)
    state, params = _one_run(one, ic, alpha_index)
    before, flags = jax.device_get(_flags(state, params, n_skip=n_start, n_keep=n_steps))
    flags = np.asarray(flags).T  # (legs, n_steps)
    before = np.asarray(before)

    intervals, onsets = [], []
    for leg in range(flags.shape[0]):
        starts, ends = _runs(flags[leg])
        intervals.append(np.stack([(n_start + starts) * cfg.dt, (n_start + ends) * cfg.dt], 1))
        # A run at offset 0 is an onset unless the leg was protracting before t_start.
        real = starts[1:] if len(starts) and starts[0] == 0 and before[leg] else starts
        onsets.append((n_start + real) * cfg.dt)
    legs = PAIR_LEGS if cfg.network is None else cfg.network.legs
    return GaitData(
        legs=tuple(legs), preset=cfg.preset, vbar=vbar, ic=ic, alpha_index=alpha_index,
        alpha=float(cfg.alpha[alpha_index]), dt=cfg.dt, n_start=n_start, n_steps=n_steps,
        period=period, protracting=flags, intervals=tuple(intervals), onsets=tuple(onsets),
        duty_factor=1.0 / (vbar + 1.0), measured=1.0 - flags.mean(axis=1),
    )  # fmt: skip


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_gait(data: GaitData, out: str | Path) -> Path:
    """Footfall diagram of ``data``: one row per leg (``data.legs`` top to bottom), black bars
    over protraction (swing), stance blank; measured duty factors at the right margin. Saves a
    PNG at dpi 130 and returns its path."""
    plt = _pyplot()
    n = len(data.legs)
    fig, ax = plt.subplots(figsize=(9.0, 1.4 + 0.42 * n), constrained_layout=True)
    for row, iv in enumerate(data.intervals):
        y = n - 1 - row
        ax.broken_barh([(a, b - a) for a, b in iv], (y - 0.35, 0.7), facecolors="black")
        ax.text(1.01, y, f"{data.measured[row]:.3f}", transform=ax.get_yaxis_transform(),
                va="center", ha="left", fontsize=8)  # fmt: skip
    ax.text(1.01, n - 0.45, "measured\nduty factor", transform=ax.get_yaxis_transform(),
            va="bottom", ha="left", fontsize=7)  # fmt: skip
    ax.set_yticks(range(n), list(reversed(data.legs)))
    ax.set_ylim(-0.6, n - 0.4)
    ax.set_xlim(data.t_start, data.t_end)
    ax.set_xlabel("time (black: protraction / swing)")
    for side in ("top", "right"):
        ax.spines[side].set_visible(False)
    alpha = "alpha" if data.preset == "pair" else "alpha factor"
    ax.set_title(
        f"{data.preset}: vbar = {data.vbar:g}, ic = {data.ic}, {alpha} = {data.alpha:g}; "
        f"duty factor 1/(vbar+1) = {data.duty_factor:.3f}",
        fontsize=9,
    )
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=130)
    plt.close(fig)
    return out


def gait(cfg: _config.Config, vbar: float, out: str | Path, **kw) -> Path:
    """``plot_gait(gait_data(cfg, vbar, **kw), out)``."""
    return plot_gait(gait_data(cfg, vbar, **kw), out)
