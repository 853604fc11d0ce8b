"""Leg networks: named legs, coupling entries ``{mechanism, from, to, alpha}``, the presets, the
coupling tensor ``alpha[k, sender, receiver]`` of eq. 5 and seeded initial states (Fig. 2).

A network is validated once, here (``parse``), into an immutable ``Network``; ``legjax.config``
calls it for every preset other than ``"pair"``, whose one-coupling grid keeps its own, older
path (``simulate.pair_grid``). Tensor channels ``k`` are those of ``CHANNELS`` below.

Mechanism variants, per coupling entry (``variant`` key; ``"paper"`` is eqs. 2-4):

- M2 ``"duration"`` (Espenschied et al. 1993): M2 is active for ``duration`` time units after
  the sender's switch to retraction, instead of while the sender lies in the position window
  ``[(1 - c) IAEP, IAEP]``. With a constant AEP the two agree when
  ``duration = c IAEP / |v_r|``; the duration form keeps its length in *time* as speed changes.
- M3 ``"velocity"`` (a velocity-dependent gain, Sect. 6 after Cruse et al. 1998, who give no
  closed form the paper quotes): the gain grows linearly with walking speed,
  ``alpha_eff = alpha * vbar / vbar_ref`` (``vbar_ref`` default 1, where it equals ``alpha``).
- Mechanism 4 (targeting, Cruse et al. 1998: "one leg modifies the AEP of a more posterior
  leg"): ``AEP_i = IAEP + alpha * M4(x_j)`` with ``M4 = (x_j - IAEP) / D`` while the sender
  retracts (stands) and 0 while it protracts, the AEP analogue of eq. 4; ``alpha = D`` puts the
  receiver's AEP at the sender's current position (in leg-centred coordinates), ``alpha = 0``
  leaves it at the IAEP. Its channel is an AEP channel beside the PEP channels.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

# Channels k of the coupling tensor alpha[k, sender, receiver]: the paper's M1-M3 (eqs. 2-4)
# shift the receiver's PEP; "M4" (targeting) shifts its AEP; "M2T" is M2 by duration after the
# sender's switch to retraction instead of by position (the forms are in ``Coupling`` below).
CHANNELS = ("M1", "M2", "M3", "M4", "M2T")

HEXAPOD_LEGS = ("L1", "L2", "L3", "R1", "R2", "R3")
DEFAULT_REFERENCE = "L3"
MAX_IC = 10**6  # initial states are drawn (and their clusters counted) per slice, in memory
VARIANTS = {1: ("paper",), 2: ("paper", "duration"), 3: ("paper", "velocity"), 4: ("paper",)}
_ENTRY_KEYS = {"mechanism", "from", "to", "alpha", "group", "variant", "duration", "vbar_ref"}


class NetworkError(ValueError):
    """A network definition problem (re-raised by ``legjax.config`` as ``ConfigError``)."""


@dataclasses.dataclass(frozen=True)
class Coupling:
    """One coupling entry: mechanism ``mechanism`` from leg ``sender`` to leg ``receiver``.

    alpha: coupling strength (eq. 5; position units like the PEP shift it causes).
    group: optional name; ``sweep.group`` scales every entry of the named group(s).
    variant: "paper" (eqs. 2-4), "duration" (M2) or "velocity" (M3): module docstring.
    duration: M2 "duration" only, active time after the sender's switch to retraction.
    vbar_ref: M3 "velocity" only, the speed at which the gain equals ``alpha``.
    """

    mechanism: int
    sender: str
    receiver: str
    alpha: float
    group: str = ""
    variant: str = "paper"
    duration: float | None = None
    vbar_ref: float = 1.0

    @property
    def channel(self) -> int:
        """Index ``k`` into ``CHANNELS`` (M3 "velocity" shares M3's channel: its gain
        is folded into the per-run tensor)."""
        if self.mechanism == 2 and self.variant == "duration":
            return CHANNELS.index("M2T")
        return CHANNELS.index(f"M{self.mechanism}")

    def groups(self) -> set[str]:
        """Groups the entry belongs to: its own, ``m<k>`` for its mechanism, and ``all``."""
        return {g for g in (self.group, f"m{self.mechanism}", "all") if g}

    def to_dict(self) -> dict[str, Any]:
        d = {"mechanism": self.mechanism, "from": self.sender, "to": self.receiver,
             "alpha": self.alpha}  # fmt: skip
        if self.group:
            d["group"] = self.group
        if self.variant != "paper":
            d["variant"] = self.variant
        if self.duration is not None:
            d["duration"] = self.duration
        if self.variant == "velocity":
            d["vbar_ref"] = self.vbar_ref
        return d


@dataclasses.dataclass(frozen=True)
class Network:
    """A validated network.

    legs: names, in tensor order. reference: the leg every other leg is phased against.
    couplings: the entries. scaled: the groups ``sweep.alpha`` scales (its values are factors).
    n_ic, seed: random initial states per (alpha, vbar) slice and their seed (``initial_states``).
    """

    preset: str
    legs: tuple[str, ...]
    couplings: tuple[Coupling, ...]
    reference: str
    scaled: tuple[str, ...]
    n_ic: int
    seed: int

    @property
    def ref(self) -> int:
        return self.legs.index(self.reference)

    @property
    def phased(self) -> tuple[str, ...]:
        """Legs with a phase (all but the reference), in tensor order."""
        return tuple(leg for leg in self.legs if leg != self.reference)

    def is_scaled(self, c: Coupling) -> bool:
        return bool(c.groups() & set(self.scaled))

    def tensor(self, vbar: float, scale: float = 1.0) -> np.ndarray:
        """``alpha[k, j, i]`` (len(CHANNELS), L, L) at speed ``vbar``, with the swept groups'
        entries multiplied by ``scale`` (eq. 5; channels in ``CHANNELS``)."""
        L = len(self.legs)
        a = np.zeros((len(CHANNELS), L, L))
        for c in self.couplings:
            v = c.alpha * (scale if self.is_scaled(c) else 1.0)
            if c.variant == "velocity":
                v = v * vbar / c.vbar_ref
            a[c.channel, self.legs.index(c.sender), self.legs.index(c.receiver)] += v
        return a

    def tensor_rows(self, vbar: np.ndarray, scale: np.ndarray) -> np.ndarray:
        """``tensor(vbar[r], scale[r])`` for every row r, (rows, len(CHANNELS), L, L), with
        the same floating-point operations in the same order (so equal bit for bit), without a
        Python loop over rows."""
        vbar, scale = np.asarray(vbar, np.float64), np.asarray(scale, np.float64)
        L = len(self.legs)
        a = np.zeros((len(vbar), len(CHANNELS), L, L))
        for c in self.couplings:
            v = c.alpha * (scale if self.is_scaled(c) else np.ones_like(scale))
            if c.variant == "velocity":
                v = v * vbar / c.vbar_ref
            a[:, c.channel, self.legs.index(c.sender), self.legs.index(c.receiver)] += v
        return a

    def durations(self) -> tuple[tuple[int, int, float], ...]:
        """Static ``(sender, receiver, duration)`` of every M2 "duration" entry."""
        return tuple(
            (self.legs.index(c.sender), self.legs.index(c.receiver), float(c.duration))
            for c in self.couplings
            if c.channel == CHANNELS.index("M2T")
        )

    def initial_states(
        self, ipep: float, iaep: float, idx: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """``x0 (n, L)``, ``prot0 (n, L)`` bool for the initial states ``idx`` (default: all
        ``n_ic``): every leg uniform in [IPEP, IAEP] x {v_p, v_r} (the Fig. 2 protocol).
        Initial state ``i`` is drawn from its own stream ``numpy.random.default_rng([seed,
        i])``, so it depends on (seed, i) only: chunking, reordering or growing a sweep never
        changes which state a run gets, and a chunk draws only its own states."""
        L = len(self.legs)
        idx = range(self.n_ic) if idx is None else idx
        x0, prot0 = np.empty((len(idx), L)), np.empty((len(idx), L), bool)
        for n, i in enumerate(idx):
            rng = np.random.default_rng([self.seed, int(i)])
            x0[n] = rng.uniform(ipep, iaep, L)
            prot0[n] = rng.integers(0, 2, L).astype(bool)
        return x0, prot0

    def data(self) -> dict[str, Any]:
        """The network section as resolved (presets expanded), for the config and the cube."""
        return {"preset": self.preset, "legs": list(self.legs), "reference": self.reference,
                "couplings": [c.to_dict() for c in self.couplings]}  # fmt: skip


def hexapod_couplings() -> list[dict[str, Any]]:
    """The Fig. 2 caption's network: M1 (-0.6) and M2 (1) forward along each side (L3->L2,
    L2->L1, R3->R2, R2->R1), M3 (0.6) backward (L1->L2, L2->L3, R1->R2, R2->R3), and M2 (0.1)
    and M3 (0.9) both ways across the body (L1-R1, L2-R2, L3-R3)."""
    out = []
    for side in "LR":
        for rear, front in ((3, 2), (2, 1)):
            s, r = f"{side}{rear}", f"{side}{front}"
            out.append({"mechanism": 1, "from": s, "to": r, "alpha": -0.6, "group": "ipsi_m1"})
            out.append({"mechanism": 2, "from": s, "to": r, "alpha": 1.0, "group": "ipsi_m2"})
        for front, rear in ((1, 2), (2, 3)):
            s, r = f"{side}{front}", f"{side}{rear}"
            out.append({"mechanism": 3, "from": s, "to": r, "alpha": 0.6, "group": "ipsi_m3"})
    for seg in (1, 2, 3):
        for s, r in ((f"L{seg}", f"R{seg}"), (f"R{seg}", f"L{seg}")):
            out.append({"mechanism": 2, "from": s, "to": r, "alpha": 0.1, "group": "contra_m2"})
            out.append({"mechanism": 3, "from": s, "to": r, "alpha": 0.9, "group": "contra_m3"})
    return out


PRESETS = {"hexapod": (HEXAPOD_LEGS, hexapod_couplings)}


def parse(net: dict, sweep: dict, *, preset: str) -> Network:
    """Validate ``[network]`` (legs, couplings, reference) and the network keys of
    ``[sweep]`` (group, ic = {num, seed}) into a ``Network``. Raises ``NetworkError`` naming
    the key."""
    if "mechanism" in net:
        raise NetworkError(
            "network.mechanism is for the pair preset; a network gives each coupling entry "
            "its own mechanism"
        )
    if preset in PRESETS:
        legs0, couplings0 = PRESETS[preset]
        legs = net.get("legs", list(legs0))
        raw = net.get("couplings", couplings0())
    else:
        for key in ("legs", "couplings"):
            if key not in net:
                raise NetworkError(f'network.preset = "{preset}" needs network.{key}')
        legs, raw = net["legs"], net["couplings"]
    if not isinstance(legs, list) or len(legs) < 2 or not all(isinstance(x, str) for x in legs):
        raise NetworkError(f"network.legs must be a list of at least two names, got {legs!r}")
    if len(set(legs)) != len(legs):
        raise NetworkError(f"network.legs has duplicate names: {legs}")
    if not isinstance(raw, list) or not raw:
        raise NetworkError("network.couplings must be a non-empty list of tables "
                           "{mechanism, from, to, alpha}")  # fmt: skip
    couplings = tuple(_entry(i, e, legs) for i, e in enumerate(raw))
    seen: dict[tuple, int] = {}
    for i, c in enumerate(couplings):
        key = (c.mechanism, c.sender, c.receiver)
        if key in seen:
            raise NetworkError(
                f"network.couplings[{i}] duplicates entry [{seen[key]}]: M{c.mechanism} "
                f"{c.sender} -> {c.receiver} (give one entry per mechanism and leg pair)"
            )
        seen[key] = i

    default_ref = DEFAULT_REFERENCE if DEFAULT_REFERENCE in legs else legs[0]
    reference = net.get("reference", default_ref)
    if reference not in legs:
        raise NetworkError(f"network.reference = {reference!r} is not a leg; legs: {legs}")

    group = sweep.get("group", "all")
    scaled = [group] if isinstance(group, str) else group
    if not isinstance(scaled, list) or not scaled or not all(isinstance(g, str) for g in scaled):
        raise NetworkError(f"sweep.group must be a group name or a list of them, got {group!r}")
    known = set().union(*(c.groups() for c in couplings))
    for g in scaled:
        if g not in known:
            raise NetworkError(f"sweep.group: no coupling belongs to group {g!r}; groups: "
                               f"{', '.join(sorted(known))}")  # fmt: skip

    ic = sweep.get("ic", {})
    if not isinstance(ic, dict):
        raise NetworkError(f"sweep.ic must be a table {{num, seed}}, got {ic!r}")
    if "start" in ic:
        raise NetworkError("sweep.ic.start is for the pair preset; network initial states are "
                           "drawn from sweep.ic = {num, seed}")  # fmt: skip
    for key in ic:
        if key not in ("num", "seed"):
            raise NetworkError(f"unknown key sweep.ic.{key}; allowed for networks: num, seed")
    num, seed = ic.get("num", 100), ic.get("seed", 0)
    for key, v, lo in (("num", num, 1), ("seed", seed, 0)):
        if isinstance(v, bool) or not isinstance(v, int) or v < lo:
            raise NetworkError(f"sweep.ic.{key} must be an integer >= {lo}, got {v!r}")
    if seed >= 2**63:
        raise NetworkError(f"sweep.ic.seed must be below 2^63, got {seed}")
    if num > MAX_IC:
        raise NetworkError(f"sweep.ic.num = {num} is above {MAX_IC:,} initial states")
    return Network(preset=preset, legs=tuple(legs), couplings=couplings, reference=reference,
                   scaled=tuple(scaled), n_ic=num, seed=seed)  # fmt: skip


def _entry(i: int, e: Any, legs: list[str]) -> Coupling:
    where = f"network.couplings[{i}]"
    if not isinstance(e, dict):
        raise NetworkError(f"{where} must be a table {{mechanism, from, to, alpha}}, got {e!r}")
    for key in e:
        if key not in _ENTRY_KEYS:
            raise NetworkError(
                f"unknown key {where}.{key}; allowed: {', '.join(sorted(_ENTRY_KEYS))}"
            )
    for key in ("mechanism", "from", "to", "alpha"):
        if key not in e:
            raise NetworkError(
                f"{where} needs {key!r} (entries are {{mechanism, from, to, alpha}})"
            )
    m = e["mechanism"]
    if isinstance(m, bool) or not isinstance(m, int) or m not in VARIANTS:
        raise NetworkError(f"{where}.mechanism must be 1, 2, 3 or 4, got {m!r}")
    for key in ("from", "to"):
        if e[key] not in legs:
            raise NetworkError(f"{where}.{key} = {e[key]!r} is not a leg; legs: {legs}")
    if e["from"] == e["to"]:
        raise NetworkError(f"{where}: self-coupling {e['from']} -> {e['to']} is not allowed")
    alpha = _finite(f"{where}.alpha", e["alpha"])
    variant = e.get("variant", "paper")
    if variant not in VARIANTS[m]:
        raise NetworkError(f"{where}.variant = {variant!r} is not a variant of M{m}; allowed: "
                           f"{', '.join(VARIANTS[m])}")  # fmt: skip
    duration = e.get("duration")
    if (variant == "duration") != (duration is not None):
        raise NetworkError(f'{where}: "duration" goes with variant = "duration" (M2) and only '
                           "with it")  # fmt: skip
    if duration is not None and not _finite(f"{where}.duration", duration) > 0:
        raise NetworkError(f"{where}.duration must be > 0, got {duration}")
    vbar_ref = e.get("vbar_ref", 1.0)
    if "vbar_ref" in e and variant != "velocity":
        raise NetworkError(f'{where}: "vbar_ref" goes with variant = "velocity" (M3) only')
    if not _finite(f"{where}.vbar_ref", vbar_ref) > 0:
        raise NetworkError(f"{where}.vbar_ref must be > 0, got {vbar_ref}")
    group = e.get("group", "")
    if not isinstance(group, str):
        raise NetworkError(f"{where}.group must be a string, got {group!r}")
    return Coupling(mechanism=m, sender=e["from"], receiver=e["to"], alpha=alpha, group=group,
                    variant=variant, duration=None if duration is None else float(duration),
                    vbar_ref=float(vbar_ref))  # fmt: skip


def _finite(key: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
        raise NetworkError(f"{key} must be a finite number, got {v!r}")
    return float(v)
