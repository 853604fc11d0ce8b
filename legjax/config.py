"""Sweep configuration: TOML in, a validated immutable ``Config`` out.

Every key is documented in ``docs/config.md``. Validation happens once, here, with messages
that name the key and the allowed values; nothing downstream re-checks. Time is measured in
units where ``v_p = 1`` by default, so ``v_r = -vbar`` and an uncoupled period is
``D / v_p + D / (vbar v_p)`` (``2 + 2 / vbar`` with the defaults).
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import math
import re
import tomllib
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from legjax import network as _network

STARTS = ("retraction", "protraction")
METHODS = ("euler", "exact")
DTYPES = ("float64", "float32")
PRESETS = ("pair", *_network.PRESETS, "custom")

# section -> key -> default (None: required or derived). The defaults are the paper's.
DEFAULTS: dict[str, dict[str, Any]] = {
    "model": {"iaep": 1.0, "ipep": -1.0, "vp": 1.0, "c": 0.1},
    "network": {"preset": "pair", "mechanism": 1},
    "sweep": {
        "vbar": {"start": 0.1, "stop": 1.0, "num": 50},
        "alpha": [-0.6],
        "ic": {"num": 200, "start": ["retraction", "protraction"]},
    },
    "integrate": {
        "method": "euler",
        "dt": 0.01,
        "transient": 50.0,
        "window": 100.0,
        "dtype": "float64",
    },
    "reduce": {"bin_width": 0.0075},
    "output": {"path": "results/cube.nc"},
    "run": {"chunk_size": "auto", "max_memory": "1GiB", "executor": "local"},
}
# Optional keys: accepted and validated, but only written into the resolved config (and so the
# hash) where they matter or where the user set them, so adding one leaves existing hashes as
# they were. section -> key -> default.
OPTIONAL: dict[str, dict[str, Any]] = {
    "integrate": {"max_events": 64},
    "network": {"legs": None, "couplings": None, "reference": _network.DEFAULT_REFERENCE},
    "sweep": {"group": "all"},
    "reduce": {"cluster_tol": 0.02, "cluster_min_size": 2},
    "run": {"address": "", "workers": 2},
}
EXECUTORS = ("local", "dask")
# "auto" chunks stop here: bigger ones gain nothing and lose locality (the exact engine took
# 49-84 s for the dense M1 sweep in 466,033-run chunks against 19-27 s in 1,024-16,384,
# docs/performance.md), and progress and resume work per chunk.
AUTO_CHUNK_MAX = 16384
# The exact pair engine's run queue holds 1,024 lanes per device whatever the chunk, so a
# bigger chunk only spreads its per-chunk costs (one call, its inputs, the refills) over more
# runs: the dense M1 sweep's second call took 1.32 s in chunks of 65,536 against 2.35 s in
# 16,384 (first call 3.24 vs 3.70 s; quiet machine, benchmarks/bench_shortcut.py).
AUTO_CHUNK_MAX_EXACT_PAIR = 65536
# Euler resolution: every phase a run passes through (protraction D/v_p, retraction
# D/(vbar v_p), the M2 window c IAEP/|v_r|) must last at least this many steps of dt
# (docs/config.md). 5 refuses dt = 0.5 with the paper's D = 2, v_p = 1, and keeps the paper's
# dt = 0.01 for every shipped config (the tightest, M2 at vbar = 1, has 10 steps per window).
STEPS_PER_PHASE = 5
_UNITS = {"": 1, "b": 1, "kb": 10**3, "mb": 10**6, "gb": 10**9, "kib": 2**10, "mib": 2**20,
          "gib": 2**30}  # fmt: skip
_GRID_KEYS = {"start", "stop", "num"}
MAX_AXIS = 10**7  # values per grid axis (vbar, alpha, ic): the axes are held in memory
MIN_BIN_WIDTH = 1e-6  # a density has ceil(1 / bin_width) bins
_IC_KEYS = {"num", "start"}


class ConfigError(ValueError):
    """A configuration problem, with a message that names the offending key."""


@dataclasses.dataclass(frozen=True)
class Config:
    """A validated sweep configuration (all quantities in config units, v_p = 1 default).

    vbar: (nv,) float, normalized speeds -v_r / v_p.
    alpha: (na,) float, coupling strengths of ``mechanism`` from L1 to L2.
    x0: (ni,) float, initial positions of L2, equally spaced in [ipep, iaep].
    starts: initial velocity families of L2 ("retraction" and/or "protraction").
    n_transient, n_window: step counts (transient / dt, window / dt). For the exact method
        they are only nominal (rounded; what an Euler run at ``dt`` would take).
    max_events: switches per cycle the exact engine processes before handling the rest of
        the cycle as chatter (``docs/exact-spec.md``); unused by Euler.
    data: the full resolved config as nested dicts (defaults filled in).
    network: the validated ``legjax.network.Network`` for every preset but "pair" (None
        there). For networks ``alpha`` holds the factors that scale the swept coupling
        groups, ``mechanism`` is 0, ``x0`` and ``starts`` are empty (initial states come from
        ``network.initial_states``).
    """

    iaep: float
    ipep: float
    vp: float
    c: float
    preset: str
    mechanism: int
    vbar: np.ndarray
    alpha: np.ndarray
    x0: np.ndarray
    starts: tuple[str, ...]
    method: str
    dt: float
    transient: float
    window: float
    dtype: str
    bin_width: float
    path: str
    chunk_size: int
    n_transient: int
    n_window: int
    max_events: int
    data: dict = dataclasses.field(repr=False, compare=False)
    network: _network.Network | None = dataclasses.field(default=None, compare=False)
    cluster_tol: float = 0.02
    cluster_min_size: int = 2
    max_memory: int = 2**30
    executor: str = "local"
    address: str = ""
    workers: int = 2

    @property
    def grid_shape(self) -> tuple[int, ...]:
        """Runs of the sweep as a grid: (start, alpha, vbar, ic) for a pair, (alpha, vbar,
        ic) for a network."""
        if self.network is None:
            return (len(self.starts), len(self.alpha), len(self.vbar), len(self.x0))
        return (len(self.alpha), len(self.vbar), self.network.n_ic)

    @property
    def n_runs(self) -> int:
        return math.prod(self.grid_shape)

    @property
    def D(self) -> float:  # noqa: N802  (the paper's name)
        """Range of motion |IAEP - IPEP|."""
        return abs(self.iaep - self.ipep)

    def toml(self) -> str:
        """The full resolved config as TOML text (stored in every cube)."""
        return tomli_w.dumps(self.data)

    def hash(self) -> str:
        """sha256 of the resolved TOML minus the output path and the ``[run]`` section: the
        path names a run and ``[run]`` (chunking, memory, executor) says how it is computed,
        neither changes a result, so neither may make a resumed sweep look like another."""
        data = copy.deepcopy(self.data)
        data.get("output", {}).pop("path", None)
        data.pop("run", None)
        return hashlib.sha256(tomli_w.dumps(data).encode()).hexdigest()


def parse_value(text: str) -> Any:
    """A ``--set`` value read as TOML (``10``, ``[0.78, 0.85]``, ``{start=0.1, ...}``, ``"x"``);
    anything that is not valid TOML is taken as a bare string (so paths need no quotes)."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_override(data: dict, assignment: str) -> None:
    """Apply one ``KEY=VALUE`` with a dotted key, in place."""
    if "=" not in assignment:
        raise ConfigError(f"--set {assignment!r}: expected KEY=VALUE, e.g. sweep.vbar.num=10")
    key, text = assignment.split("=", 1)
    parts = key.strip().split(".")
    if len(parts) < 2 or not all(parts):
        raise ConfigError(f"--set {key!r}: expected a dotted key such as integrate.dt")
    node = data
    for i, part in enumerate(parts[:-1]):
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            where = ".".join(parts[: i + 1])
            raise ConfigError(f"--set {key}: {where} is {child!r}, not a table")
        node = child
    node[parts[-1]] = parse_value(text.strip())


def read_toml(path: Path) -> dict:
    """The TOML file at ``path`` as a dict; a missing, unreadable, non-UTF-8 or malformed
    file raises ``ConfigError`` (one line naming it). Shared by sweep and chart configs."""
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ConfigError(f"config file not found: {path}") from None
    except OSError as e:
        raise ConfigError(f"cannot read config {path}: {e.strerror}") from None
    except UnicodeDecodeError as e:
        raise ConfigError(f"{path}: not UTF-8 text (byte {e.start}): a config is TOML") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: malformed TOML: {e}") from None


def load(path: str | Path, overrides: list[str] | tuple[str, ...] = ()) -> Config:
    """Read, override and validate a TOML config file."""
    path = Path(path)
    data = read_toml(path)
    _check_keys(data)
    user = copy.deepcopy(data)  # what the user set, to tell it from defaults
    data = _with_defaults(data)
    for assignment in overrides:
        apply_override(data, assignment)
        apply_override(user, assignment)
    return from_dict(data, user=user)


def _with_defaults(data: dict) -> dict:
    full = copy.deepcopy(DEFAULTS)
    for section, values in data.items():
        full[section].update(copy.deepcopy(values))
    return full


def from_dict(data: dict, *, user: dict | None = None) -> Config:
    """Validate a nested dict (as read from TOML) into a ``Config``.

    user: the keys the user set (default: ``data`` itself), so that network configs are not
    handed the pair defaults (``network.mechanism``, ``sweep.alpha``, ``sweep.ic.start``).
    """
    _check_keys(data)
    user = data if user is None else user
    full = _with_defaults(data)
    model = _model(full["model"])
    preset = _choice("network.preset", full["network"]["preset"], PRESETS)
    vbar = _grid("sweep.vbar", full["sweep"]["vbar"])
    if np.any(vbar <= 0):
        raise ConfigError(f"sweep.vbar must be > 0 (vbar = -v_r / v_p), got min {vbar.min()}")
    if preset == "pair":
        mechanism, alpha, x0, starts = _pair(full)
        network, uses_m2_window = None, mechanism == 2
    else:
        mechanism, x0, starts = 0, np.empty(0), ()
        network, alpha = _network_section(full, user)
        uses_m2_window = any(c.channel == 1 for c in network.couplings)
    integ = _integrate(full["integrate"], model, vbar, network, uses_m2_window)
    red = _reduce(full["reduce"], network)
    path = full["output"]["path"]
    if not isinstance(path, str) or not path:
        raise ConfigError(f"output.path must be a non-empty string, got {path!r}")
    run = _run(full["run"], network, integ["method"])
    return Config(
        **model, preset=preset, mechanism=int(mechanism), vbar=vbar, alpha=alpha, x0=x0,
        starts=tuple(starts), **integ, **red, path=path, data=full, network=network, **run,
    )  # fmt: skip


def _model(m: dict) -> dict[str, float]:
    """``[model]``: iaep > ipep, vp > 0, c in (0, 1)."""
    iaep, ipep = _num("model.iaep", m["iaep"]), _num("model.ipep", m["ipep"])
    vp, c = _num("model.vp", m["vp"]), _num("model.c", m["c"])
    if not iaep > ipep:
        raise ConfigError(f"model.iaep ({iaep}) must be greater than model.ipep ({ipep})")
    if not vp > 0:
        raise ConfigError(f"model.vp must be > 0 (protraction velocity), got {vp}")
    if not 0 < c < 1:
        raise ConfigError(f"model.c must lie in (0, 1) (M2 window, eq. 3), got {c}")
    return {"iaep": iaep, "ipep": ipep, "vp": vp, "c": c}


def _integrate(integ: dict, model: dict, vbar: np.ndarray, network, uses_m2_window: bool):
    """``[integrate]``: method, dtype, dt, transient, window and their step counts, checked
    against the slowest cycle and (Euler) the M2 window and durations."""
    method = _choice("integrate.method", integ["method"], METHODS)
    exact = method == "exact"
    if exact:  # recorded in the exact cube's config; Euler configs keep their old hashes
        integ.setdefault("max_events", OPTIONAL["integrate"]["max_events"])
    max_events = _int("integrate.max_events", integ.get("max_events", 64), 1)
    dtype = _choice("integrate.dtype", integ["dtype"], DTYPES)
    dt = _num("integrate.dt", integ["dt"])
    transient = _num("integrate.transient", integ["transient"])
    window = _num("integrate.window", integ["window"])
    if not dt > 0:
        raise ConfigError(f"integrate.dt must be > 0, got {dt}")
    if transient < 0:
        raise ConfigError(f"integrate.transient must be >= 0, got {transient}")
    _check_times(model, vbar, dt, transient, window)
    iaep, vp, c = model["iaep"], model["vp"], model["c"]
    if not exact and uses_m2_window and float(vbar.max()) * vp * dt >= c * abs(iaep):
        raise ConfigError(
            f"integrate.dt = {dt} is too large for the M2 window: a retracting sender moves "
            f"vbar v_p dt = {vbar.max() * vp * dt:.4g} per step, not less than the window "
            f"c IAEP = {c * abs(iaep):.4g}, so M2 could be skipped"
        )
    if not exact:
        D = iaep - model["ipep"]
        check_resolution(dt, D, vp, float(vbar.max()), c * abs(iaep) if uses_m2_window else None)
    for j, i, d in network.durations() if network else ():
        if d < dt:
            raise ConfigError(
                f"M2 duration {d} of {network.legs[j]} -> {network.legs[i]} is shorter than "
                f"integrate.dt = {dt}: the mechanism would never act"
            )
    # The exact engine has no step: durations need not be whole steps, and its step counts
    # are only nominal.
    if exact:
        n_transient, n_window = _nominal_steps(transient, window, dt)
    else:
        n_transient = _steps("integrate.transient", transient, dt)
        n_window = _steps("integrate.window", window, dt)
        if n_transient + n_window >= 2**31 - 1:
            raise ConfigError("integrate: transient + window needs more than 2^31 steps")
    return {"method": method, "dt": dt, "transient": transient, "window": window,
            "dtype": dtype, "n_transient": n_transient, "n_window": n_window,
            "max_events": max_events}  # fmt: skip


def _check_times(model: dict, vbar: np.ndarray, dt, transient, window) -> None:
    """The window must hold one cycle of the slowest run, the transient none or one."""
    D, vp = model["iaep"] - model["ipep"], model["vp"]
    longest = D / vp + D / (float(vbar.min()) * vp)
    if window < longest:
        raise ConfigError(
            f"integrate.window = {window} is shorter than one cycle of the slowest run "
            f"(D/v_p + D/(vbar v_p) = {longest:.4g} at vbar = {vbar.min():g}): no phase "
            "could be defined"
        )
    if 0 < transient < longest:
        raise ConfigError(
            f"integrate.transient = {transient} is shorter than one cycle of the slowest run "
            f"({longest:.4g}); use 0 to measure from t = 0 or at least one cycle"
        )


def _nominal_steps(transient: float, window: float, dt: float) -> tuple[int, int]:
    """The exact method's nominal step counts (what Euler at ``dt`` would take)."""
    n_t, n_w = transient / dt, window / dt
    if not (math.isfinite(n_t) and math.isfinite(n_w)) or n_t + n_w >= 2**63:
        raise ConfigError(f"integrate.dt = {dt} is too small for transient + window = "
                          f"{transient + window} (the nominal step count overflows)")  # fmt: skip
    return round(n_t), round(n_w)


def _reduce(red: dict, network) -> dict:
    """``[reduce]``: bin width; cluster tolerance and minimum size (networks record them)."""
    bin_width = _num("reduce.bin_width", red["bin_width"])
    if not 0 < bin_width <= 1:
        raise ConfigError(f"reduce.bin_width must lie in (0, 1], got {bin_width}")
    if bin_width < MIN_BIN_WIDTH:
        raise ConfigError(f"reduce.bin_width = {bin_width} is below {MIN_BIN_WIDTH:g}: "
                          "more than 10^6 bins per density")  # fmt: skip
    if network is not None:  # multistability counts exist for networks only
        for key, value in OPTIONAL["reduce"].items():
            red.setdefault(key, value)
    cluster_tol = _num("reduce.cluster_tol", red.get("cluster_tol", 0.02))
    if not 0 < cluster_tol < 0.5:
        raise ConfigError(f"reduce.cluster_tol must lie in (0, 0.5) cycles, got {cluster_tol}")
    cluster_min = _int("reduce.cluster_min_size", red.get("cluster_min_size", 2), 1)
    return {"bin_width": bin_width, "cluster_tol": cluster_tol, "cluster_min_size": cluster_min}


def _run(run: dict, network, method: str = "euler") -> dict:
    """``[run]``: memory budget, chunk size ("auto": from the budget, at most
    ``AUTO_CHUNK_MAX``, ``AUTO_CHUNK_MAX_EXACT_PAIR`` for exact pairs), executor."""
    max_memory = _bytes("run.max_memory", run["max_memory"])
    chunk = run["chunk_size"]
    if chunk == "auto":
        legs = 2 if network is None else len(network.legs)
        channels = 3 if network is None else 5
        cap = AUTO_CHUNK_MAX_EXACT_PAIR if network is None and method == "exact" else AUTO_CHUNK_MAX
        chunk = max(1, min(cap, max_memory // bytes_per_run(legs, channels)))
    elif isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 1:
        raise ConfigError(
            f'run.chunk_size must be "auto" or an integer >= 1 (runs per chunk), got {chunk!r}'
        )
    executor = _choice("run.executor", run["executor"], EXECUTORS)
    address = run.get("address", "")
    if not isinstance(address, str):
        raise ConfigError(f'run.address must be a string ("" = a LocalCluster), got {address!r}')
    workers = _int("run.workers", run.get("workers", 2), 1)
    return {"chunk_size": chunk, "max_memory": max_memory, "executor": executor,
            "address": address, "workers": workers}  # fmt: skip


def _int(key: str, value: Any, lo: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < lo:
        raise ConfigError(f"{key} must be an integer >= {lo}, got {value!r}")
    return value


def alpha_sign_note(key: str, mechanism: int, alpha) -> str | None:
    """The warning for strengths of the sign the paper does not take (alpha_1 > 0, or
    alpha_2, alpha_3 < 0), None when all are the paper's; such values are still computed."""
    a = np.asarray(alpha, dtype=float)
    if np.all(a <= 0 if mechanism == 1 else a >= 0):
        return None
    want = "<= 0 (M1 delays)" if mechanism == 1 else ">= 0 (M2/M3 advance)"
    return (f"{key}: the paper takes alpha_{mechanism} {want}; values of the other sign are "
            "simulated as given")  # fmt: skip


def check_resolution(dt: float, D: float, vp: float, vbar_max: float, window: float | None):
    """Refuse an Euler ``dt`` too coarse to resolve the model (``ConfigError`` naming
    ``integrate.dt`` and the phase it misses).

    The rule: ``dt <= min(D/v_p, D/(vbar v_p), c IAEP/|v_r|) / STEPS_PER_PHASE``, the
    shortest protraction, retraction (at the largest vbar) and, where M2 is coupled through
    its window (``window`` = c IAEP, None otherwise), the time a retracting sender spends in
    it, ``|v_r| = vbar v_p``. D, c IAEP: position units; vp: position per time unit.
    """
    phases = {"protraction D/v_p": D / vp, "retraction D/(vbar v_p)": D / (vbar_max * vp)}
    if window is not None:
        phases["M2 window c IAEP/|v_r|"] = window / (vbar_max * vp)
    name, shortest = min(phases.items(), key=lambda kv: kv[1])
    k = STEPS_PER_PHASE
    if dt > shortest / k:
        raise ConfigError(
            f"integrate.dt = {dt} is too coarse to resolve the model: the shortest phase, "
            f"{name} = {shortest:.4g} at vbar = {vbar_max:g}, needs at least {k} steps, "
            f"so dt <= {shortest / k:.4g}"
        )


def _pair(full: dict) -> tuple[int, np.ndarray, np.ndarray, list[str]]:
    """The pair preset's mechanism, alpha, x0 (equally spaced) and starts; fills in the
    resolved ``sweep.ic``."""
    net, sw = full["network"], full["sweep"]
    for key in ("legs", "couplings", "reference"):
        if key in net:
            raise ConfigError(
                f'network.{key} is for networks; the "pair" preset is L1 -> L2 '
                'with network.mechanism (use preset = "custom" for any network)'
            )
    if "group" in sw:
        raise ConfigError('sweep.group scales network coupling groups; the "pair" preset sweeps '
                          "alpha of its one coupling directly")  # fmt: skip
    mechanism = net["mechanism"]
    if isinstance(mechanism, bool) or mechanism not in (1, 2, 3):
        raise ConfigError(f"network.mechanism must be 1, 2 or 3, got {mechanism!r}")
    alpha = _grid("sweep.alpha", sw["alpha"])
    note = alpha_sign_note("sweep.alpha", mechanism, alpha)
    if note:
        warnings.warn(note, stacklevel=3)
    ic = sw["ic"]
    if not isinstance(ic, dict):
        raise ConfigError(f"sweep.ic must be a table {{num, start}}, got {ic!r}")
    if "seed" in ic:
        raise ConfigError("sweep.ic.seed is for networks (random initial states); the pair "
                          "preset takes equally spaced positions of L2")  # fmt: skip
    _check_subkeys("sweep.ic", ic, _IC_KEYS)
    num = _axis_len("sweep.ic.num", ic.get("num", DEFAULTS["sweep"]["ic"]["num"]))
    starts = ic.get("start", DEFAULTS["sweep"]["ic"]["start"])
    if isinstance(starts, str):
        starts = [starts]
    if not isinstance(starts, list) or not starts:
        raise ConfigError(f"sweep.ic.start must be a non-empty list of {STARTS}, got {starts!r}")
    for s in starts:
        _choice("sweep.ic.start", s, STARTS)
    if len(set(starts)) != len(starts):
        raise ConfigError(f"sweep.ic.start has duplicates: {starts}")
    full["sweep"]["ic"] = {"num": num, "start": list(starts)}
    return mechanism, alpha, np.linspace(full["model"]["ipep"], full["model"]["iaep"], num), starts


def _network_section(full: dict, user: dict) -> tuple[_network.Network, np.ndarray]:
    """The validated network and its ``sweep.alpha`` (factors scaling ``sweep.group``, default
    [1.0]); rewrites the resolved config's network and sweep sections (presets expanded) and
    drops the pair-only defaults the user did not set."""
    u_net, u_sw = user.get("network", {}), user.get("sweep", {})
    net = {k: v for k, v in full["network"].items() if k != "mechanism" or k in u_net}
    sw = dict(full["sweep"])
    ic = sw["ic"] if "ic" in u_sw else {}  # not the pair's default {num = 200, start = [...]}
    user_ic = u_sw.get("ic")
    if isinstance(ic, dict) and not (isinstance(user_ic, dict) and "start" in user_ic):
        ic = {k: v for k, v in ic.items() if k != "start"}  # a --set on top of the default
    sw["ic"] = ic  # anything else is the user's: parse names the problem
    try:
        network = _network.parse(net, sw, preset=net["preset"])
    except _network.NetworkError as e:
        raise ConfigError(str(e)) from None
    alpha = _grid("sweep.alpha", sw["alpha"]) if "alpha" in u_sw else np.array([1.0])
    full["network"] = network.data()
    full["sweep"] = {**{k: v for k, v in full["sweep"].items() if k != "ic"},
                     "alpha": [float(a) for a in alpha], "group": list(network.scaled),
                     "ic": {"num": network.n_ic, "seed": network.seed}}  # fmt: skip
    return network, alpha


def _check_keys(data: dict) -> None:
    for section, values in data.items():
        if section not in DEFAULTS:
            raise ConfigError(
                f"unknown section [{section}]; allowed: {', '.join(sorted(DEFAULTS))}"
            )
        if not isinstance(values, dict):
            raise ConfigError(f"[{section}] must be a table, got {values!r}")
        _check_subkeys(section, values, {**DEFAULTS[section], **OPTIONAL.get(section, {})})


def _check_subkeys(where: str, values: dict, allowed) -> None:
    for key in values:
        if key not in allowed:
            raise ConfigError(
                f"unknown key {where}.{key}; allowed in {where}: {', '.join(sorted(allowed))}"
            )


def _num(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{key} must be a number, got {value!r}")
    if not math.isfinite(value):
        raise ConfigError(f"{key} must be finite, got {value!r}")
    return float(value)


def _choice(key: str, value: Any, allowed: tuple) -> Any:
    if value not in allowed:
        shown = ", ".join(repr(a) for a in allowed)
        raise ConfigError(f"{key} = {value!r} is not allowed; allowed: {shown}")
    return value


def _grid(key: str, value: Any) -> np.ndarray:
    """``{start, stop, num}`` (inclusive, equally spaced), a list, or a single number."""
    if isinstance(value, dict):
        _check_subkeys(key, value, _GRID_KEYS)
        missing = _GRID_KEYS - set(value)
        if missing:
            raise ConfigError(f"{key} needs {{start, stop, num}}; missing {sorted(missing)}")
        num = _axis_len(f"{key}.num", value["num"])
        start = _num(f"{key}.start", value["start"])
        stop = _num(f"{key}.stop", value["stop"])
        with np.errstate(over="ignore", invalid="ignore"):
            arr = np.linspace(start, stop, num)
        if not np.all(np.isfinite(arr)):
            raise ConfigError(f"{key}: {{start, stop}} = {{{start}, {stop}}} is too wide to "
                              "space evenly in floating point")  # fmt: skip
        if len(np.unique(arr)) != num:
            raise ConfigError(f"{key}: {num} values from {start} to {stop} are not distinct")
        return arr
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        value = [value]
    if not isinstance(value, list) or not value:
        raise ConfigError(f"{key} must be a list of numbers or {{start, stop, num}}, got {value!r}")
    _axis_len(f"{key} (length)", len(value))
    arr = np.array([_num(f"{key}[{i}]", v) for i, v in enumerate(value)])
    if len(np.unique(arr)) != len(arr):
        raise ConfigError(f"{key} has duplicate values: {value}")
    return arr


def bytes_per_run(legs: int, channels: int) -> int:
    """Estimated working memory of one run inside a chunk, in bytes (``run.max_memory`` /
    this = the "auto" chunk size). Counted in 8-byte words: the inputs (coupling tensor
    ``channels x legs^2``, state and step sizes), the scan carry (position, history word,
    timer and the phase accumulator, ~12 words per leg) and the results (~10 per leg), times 4
    for the padded host copy, the device copy, the output buffers and the host results. Memory
    does not depend on the number of steps (nothing per step is stored)."""
    words = channels * legs * legs + 3 * legs + 2 + 12 * legs + 8 + 10 * legs
    return 4 * 8 * words


def _bytes(key: str, value: Any) -> int:
    """A size: an integer number of bytes or a string such as "512MiB", "2 GB"."""
    if isinstance(value, int) and not isinstance(value, bool):
        n = value
    elif isinstance(value, str):
        m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+)\s*([kKmMgG]?i?[bB]?)\s*", value)
        unit = m.group(2).lower() if m else None
        if m is None or unit not in _UNITS:
            raise ConfigError(f'{key} = {value!r}: expected bytes or a size such as "512MiB"')
        n = int(float(m.group(1)) * _UNITS[unit])
    else:
        raise ConfigError(f'{key} must be bytes or a size such as "512MiB", got {value!r}')
    if n < 2**20:
        raise ConfigError(f"{key} = {value!r} is below 1 MiB")
    return n


def _axis_len(key: str, num: Any) -> int:
    """The length of one grid axis: an integer in [1, MAX_AXIS]."""
    num = _int(key, num, 1)
    if num > MAX_AXIS:
        raise ConfigError(f"{key} = {num} is above {MAX_AXIS:,} values per grid axis")
    return num


def _steps(key: str, duration: float, dt: float) -> int:
    n = duration / dt
    if not math.isfinite(n) or n >= 2**63:
        raise ConfigError(f"{key} = {duration} is more than 2^63 steps of dt = {dt}")
    if abs(n - round(n)) > 1e-6 * max(1.0, n):
        raise ConfigError(f"{key} = {duration} is not a whole number of steps of dt = {dt}")
    return int(round(n))
