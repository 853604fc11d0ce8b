"""Randomised bad input (issue 12, "Classes, not cases"): hypothesis draws config values
(wrong types, NaN, inf, negative, zero, huge, empty lists, unknown keys, wrong sections,
non-UTF-8 bytes) and ``--set`` strings, runs ``legjax sweep --dry-run`` in this process, and
asserts the CLI contract for bad input: either a valid estimate (exit 0), or exit 2 with
exactly one error line on stderr naming the key or the problem, never a traceback, and
nothing written at the output path. ``--dry-run`` keeps huge but valid grids from starting.

Derandomized (a fixed sequence of examples), so CI is reproducible; ``MAX_EXAMPLES`` cases.
"""

import contextlib
import copy
import io
import math
import string
from pathlib import Path

import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from legjax import cli
from legjax.config import DEFAULTS, OPTIONAL

MAX_EXAMPLES = 400

PAIR = {
    "sweep": {"vbar": {"start": 0.3, "stop": 1.0, "num": 4}, "alpha": [-0.6],
              "ic": {"num": 5, "start": ["retraction"]}},
    "integrate": {"transient": 20.0, "window": 40.0},
}  # fmt: skip
NETWORK = {
    "network": {"preset": "custom", "legs": ["a", "b", "c"], "reference": "c",
                "couplings": [{"mechanism": 1, "from": "c", "to": "b", "alpha": -0.6},
                              {"mechanism": 2, "from": "b", "to": "a", "alpha": 0.25,
                               "variant": "duration", "duration": 0.2},
                              {"mechanism": 3, "from": "a", "to": "b", "alpha": 0.5,
                               "group": "g", "variant": "velocity", "vbar_ref": 1.0}]},
    "sweep": {"vbar": [0.5, 0.9], "group": "g", "alpha": [0.5, 1.0], "ic": {"num": 4, "seed": 1}},
    "integrate": {"transient": 20.0, "window": 40.0},
}  # fmt: skip

# (section, key) of every documented key, nested grid keys, and coupling-entry keys
KEYS = [(s, k) for s in DEFAULTS for k in {**DEFAULTS[s], **OPTIONAL.get(s, {})}]
KEYS += [("sweep", "vbar", k) for k in ("start", "stop", "num", "step")]
KEYS += [("sweep", "ic", k) for k in ("num", "start", "seed", "bogus")]
ENTRY = ("mechanism", "from", "to", "alpha", "group", "variant", "duration", "vbar_ref", "x")
KEYS += [("network", "couplings", 0, k) for k in ENTRY]
KEYS += [("model", "bogus"), ("bogus", "key"), ("Model", "iaep")]
DOTTED = {f"{s}.{k}" for s in DEFAULTS for k in {**DEFAULTS[s], **OPTIONAL.get(s, {})}}

SPECIAL = [math.nan, math.inf, -math.inf, 0, -1, 0.0, -0.0, -0.5, 1e308, -1e308, 5e-324,
           10**7 + 1, 10**6, 10**30, 2**63, -(2**63), True, False, "", "x", "auto", "nan",
           [], [[]], {}, {"a": 1}, [math.nan], [0.0], [-1.0], [1.0, 1.0], [0.5, "x"],
           ["retraction", "retraction"], ["protraction"], "retraction", "1GiB", "0.5MiB",
           "2 GB", "1e400", "euler", "exact", "float16", "float32", "hexapod", "custom",
           "pair", "dask", {"start": 1.0, "stop": 1.0, "num": 3},
           {"start": 0.1, "stop": 1e308, "num": 3}, {"start": 0.5}, {"num": 0},
           {"mechanism": 9}]  # fmt: skip

scalars = st.one_of(
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(alphabet=string.printable, max_size=6),
    st.booleans(),
    st.dates(),
)
values = st.one_of(
    st.sampled_from(SPECIAL),
    scalars,
    st.lists(scalars, max_size=3),
    st.dictionaries(st.sampled_from(["start", "stop", "num", "x"]), scalars, max_size=3),
)
set_text = st.one_of(
    st.sampled_from(
        [
            "nan",
            "inf",
            "-inf",
            "0",
            "-1",
            "1e400",
            "[]",
            "{}",
            "[1, 1]",
            '"x"',
            "{start=0.1, stop=1, num=0}",
            "true",
            "1979-05-27",
            "[nan]",
            "'",
            "=",
            "{num=100000000}",
            "10000001",
            "2GiB",
        ]
    ),  # fmt: skip
    st.text(alphabet=string.printable, max_size=10),
)
set_key = st.one_of(
    st.sampled_from([".".join(map(str, k)) for k in KEYS if 0 not in k]),
    st.text(alphabet=string.ascii_lowercase + "._", max_size=12),
)
set_args = st.lists(st.tuples(set_key, set_text), max_size=2)


def _put(d: dict, path: tuple, value) -> None:
    """Set ``path`` (keys and list indices) in ``d``, making tables on the way; a path
    through a non-table replaces that value by a table."""
    node = d
    for part in path[:-1]:
        nxt = node[part] if isinstance(node, list) else node.get(part)
        if not isinstance(nxt, (dict, list)) or (isinstance(nxt, list) and not nxt):
            nxt = {}
            node[part] = nxt
        if isinstance(nxt, list) and isinstance(part, str) and not isinstance(nxt[0], dict):
            nxt = {}
            node[part] = nxt
        node = nxt
    if isinstance(node, list):
        node = node[0] if node and isinstance(node[0], dict) else {}
    node[path[-1]] = value


@st.composite
def configs(draw):
    """(TOML bytes, mutated paths): a valid base config with 1-3 keys set to drawn values,
    sometimes a whole section replaced by a non-table, sometimes non-UTF-8 bytes spliced in."""
    data = copy.deepcopy(draw(st.sampled_from([PAIR, NETWORK])))
    paths = draw(st.lists(st.sampled_from(KEYS), min_size=1, max_size=3))
    for path in paths:
        _put(data, path, draw(values))
    if draw(st.integers(0, 9)) == 0:
        section = draw(st.sampled_from(sorted(DEFAULTS)))
        data[section] = draw(scalars)
        paths = [*paths, (section,)]
    try:
        text = tomli_w.dumps(data).encode()
    except (TypeError, ValueError):  # a value TOML cannot hold: the bare base config
        text = tomli_w.dumps(PAIR).encode()
    if draw(st.integers(0, 9)) == 0:
        at = draw(st.integers(0, len(text)))
        bad = draw(st.sampled_from([b"\xff", b"\xc3\x28", b"\x80\x80", b"\xed\xa0\x80"]))
        text = text[:at] + bad + text[at:]
    return text, paths


def _names(line: str, paths, sets, cfg: Path) -> bool:
    """The error line names one of the mutated keys (its section or leaf), a --set, or the
    config file (malformed or undecodable TOML)."""
    words = {str(p) for path in paths for p in path} | {"--set", cfg.name} | DOTTED
    words |= {part for key, _ in sets for part in key.split(".") if part}
    return any(w in line for w in words)


CASES = []


@settings(
    max_examples=MAX_EXAMPLES,
    derandomize=True,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
@given(cfg=configs(), sets=set_args)
def test_bad_config_values_and_sets_never_crash(tmp_path_factory, cfg, sets):
    """Bug class: a config value or --set string that reaches numpy or the engine unchecked
    (a traceback, a MemoryError, exit 1) or a crash that leaves files behind."""
    text, paths = cfg
    d = tmp_path_factory.mktemp("fuzz")
    path, out = d / "c.toml", d / "out" / "x.nc"
    path.write_bytes(text)
    argv = ["sweep", str(path), "-o", str(out), "--dry-run", "-q"]
    for key, value in sets:
        argv += ["--set", f"{key}={value}"]
    err, std = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(std):
        try:
            rc = cli.main(argv)
        except SystemExit as e:  # argparse's own errors
            rc = e.code
    CASES.append(rc)
    lines = [x for x in err.getvalue().splitlines() if not x.startswith("legjax: warning:")]
    assert rc in (0, 2), (rc, err.getvalue())
    if rc == 0:
        assert lines == [] and "dry run" in std.getvalue(), err.getvalue()
    else:
        assert len(lines) == 1 and lines[0].startswith("legjax: error:"), err.getvalue()
        assert _names(lines[0], paths, sets, path), (lines[0], paths, sets)
    assert sorted(p.name for p in d.iterdir()) == ["c.toml"]  # nothing written


def test_fuzz_ran_every_case():
    """The count the issue asks for: every drawn case ran (printed with -s)."""
    print(
        f"fuzz cases run: {len(CASES)} ({CASES.count(0)} valid estimates, {CASES.count(2)} refused)"
    )
    assert len(CASES) >= MAX_EXAMPLES // 2


KNOWN = [  # crashes of the validation before issue 12 (traceback, exit 1), each now one line
    (PAIR, ["reduce.bin_width=1e-12"], "reduce.bin_width"),  # MemoryError, left a manifest
    (PAIR, ['integrate.method="exact"', "integrate.dt=1e-320"], "integrate.dt"),  # Overflow
    (NETWORK, ["sweep.ic={num=2, seed=100000000000000000000}"], "sweep.ic.seed"),  # at write
    (NETWORK, ["network.couplings=[{mechanism=[1], from='c', to='b', alpha=1.0}]"],
     "mechanism"),  # unhashable list
    (PAIR, ["sweep.vbar={start=0.5, stop=1.0, num=1000000000}"], "sweep.vbar.num"),  # 8 GB
]  # fmt: skip


def test_known_crashes_are_one_line(tmp_path, capsys):
    """Each input that crashed the validation before (found reading the code and by this
    file's fuzzing) is now refused in one line naming the key, exit 2; and a config that
    is not UTF-8 (UnicodeDecodeError before) names the file."""
    for i, (base, sets, key) in enumerate(KNOWN):
        path = tmp_path / f"k{i}.toml"
        path.write_text(tomli_w.dumps(base))
        argv = ["sweep", str(path), "-o", str(tmp_path / "x.nc"), "--dry-run"]
        assert cli.main(argv + [a for s in sets for a in ("--set", s)]) == 2, sets
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and key in err, (sets, err)
    path = tmp_path / "latin1.toml"
    path.write_bytes(b"[model]\niaep = 1.0 # \xff\n")
    assert cli.main(["sweep", str(path), "--dry-run"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not UTF-8" in err and "latin1.toml" in err
