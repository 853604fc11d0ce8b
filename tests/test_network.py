"""Networks (issue 4): the Fig. 2 coupling tensor, validation, seeded initial states, the
engine against the numpy baseline, pair equivalence, and the paper's Fig. 2 claims."""

import re
from pathlib import Path

import numpy as np
import pytest
from conftest import ref_network_inputs

from legjax import config, sweep
from legjax.config import ConfigError
from legjax.cube import reduce
from legjax.engine import reference, simulate
from legjax.network import HEXAPOD_LEGS

# The caption paragraph of Fig. 2, vendored verbatim from the paper text (so the test runs on a
# clean clone).
CAPTION_TEXT = Path(__file__).resolve().parent / "data" / "fig2_caption.txt"

# The Fig. 2 caption, typed from the paper: (mechanism, sender, receiver) -> alpha; all other
# entries are 0. alpha_k^{A,B} is mechanism k from A to B.
CAPTION = {
    **{(1, s, r): -0.6 for s, r in [("L3", "L2"), ("L2", "L1"), ("R3", "R2"), ("R2", "R1")]},
    **{(2, s, r): 1.0 for s, r in [("L3", "L2"), ("L2", "L1"), ("R3", "R2"), ("R2", "R1")]},
    **{(3, s, r): 0.6 for s, r in [("L1", "L2"), ("L2", "L3"), ("R1", "R2"), ("R2", "R3")]},
    **{(2, a, b): 0.1 for x, y in [("L1", "R1"), ("L2", "R2"), ("L3", "R3")]
       for a, b in [(x, y), (y, x)]},
    **{(3, a, b): 0.9 for x, y in [("L1", "R1"), ("L2", "R2"), ("L3", "R3")]
       for a, b in [(x, y), (y, x)]},
}  # fmt: skip


def hexapod(**over):
    data = {
        "network": {"preset": "hexapod"},
        "sweep": {"vbar": [0.3, 0.6, 0.9], "ic": {"num": 20, "seed": 3}},
        "integrate": {"transient": 100.0, "window": 200.0},
    }
    for k, v in over.items():
        data.setdefault(k, {}).update(v)
    return config.from_dict(data)


def _tensor_entries(tensor):
    out = {}
    for k, j, i in zip(*np.nonzero(tensor), strict=True):
        out[(int(k) + 1, HEXAPOD_LEGS[j], HEXAPOD_LEGS[i])] = tensor[k, j, i]
    return out


def test_hexapod_tensor_is_the_fig2_caption_entry_by_entry():
    net = hexapod().network
    assert net.legs == HEXAPOD_LEGS and net.reference == "L3"
    assert net.phased == ("L1", "L2", "R1", "R2", "R3")
    got = _tensor_entries(net.tensor(vbar=0.5))
    assert got == pytest.approx(CAPTION)
    assert len(got) == 24


def test_caption_table_matches_the_paper_text():
    """The table above, re-read from the caption's own equations in the paper text
    (tests/data/fig2_caption.txt)."""
    text = CAPTION_TEXT.read_text()
    caption = text[text.index("Fig. 2. Asymptotic") :].split("\n", 1)[0]
    parsed = {}
    for chain in re.findall(r"\$([^$]*)\$", caption):
        terms = re.findall(r"\\alpha_(\d)\^\{(\w\d),(\w\d)\}", chain)
        value = re.search(r"=\s*(-?[\d.]+)\s*$", chain)
        if terms and value:
            for k, s, r in terms:
                parsed[(int(k), s, r)] = float(value.group(1))
    assert parsed == CAPTION


@pytest.mark.parametrize(
    "net, match",
    [
        ({"couplings": [{"mechanism": 1, "from": "L9", "to": "L2", "alpha": -0.6}]}, "L9"),
        ({"couplings": [{"mechanism": 1, "from": "L2", "to": "L2", "alpha": -0.6}]}, "self-"),
        ({"couplings": [{"mechanism": 1, "from": "L3", "to": "L2", "alpha": -0.6},
                        {"mechanism": 1, "from": "L3", "to": "L2", "alpha": -0.3}]}, "duplicates"),
        ({"couplings": [{"mechanism": 5, "from": "L3", "to": "L2", "alpha": 1.0}]}, "mechanism"),
        ({"couplings": [{"mechanism": 1, "from": "L3", "to": "L2"}]}, "alpha"),
        ({"couplings": [{"mechanism": 1, "from": "L3", "to": "L2", "alpha": -0.6, "gain": 1}]},
         "unknown key"),
        ({"couplings": [{"mechanism": 3, "from": "L3", "to": "L2", "alpha": 1,
                         "variant": "duration"}]}, "variant"),
        ({"reference": "R7"}, "reference"),
        ({"mechanism": 2}, "pair preset"),
        ({"preset": "custom", "legs": ["A", "B"]}, "couplings"),
    ],
)  # fmt: skip
def test_network_validation_names_the_problem(net, match):
    with pytest.raises(ConfigError, match=match):
        config.from_dict({"network": {"preset": "hexapod", **net}})


@pytest.mark.parametrize(
    "data, match",
    [
        ({"sweep": {"group": "nope"}}, "group"),
        ({"sweep": {"ic": {"num": 5, "start": ["retraction"]}}}, "pair preset"),
        ({"sweep": {"ic": {"num": 0}}}, "num"),
        ({"sweep": {"ic": 5}}, "must be a table"),
        ({"sweep": {"ic": {"nmu": 5}}}, "unknown key sweep.ic.nmu"),
    ],
)
def test_network_sweep_validation(data, match):
    with pytest.raises(ConfigError, match=match):
        config.from_dict({"network": {"preset": "hexapod"}, **data})


def test_set_overrides_on_a_network_do_not_inherit_pair_defaults(tmp_path):
    path = tmp_path / "hex.toml"
    path.write_text('[network]\npreset = "hexapod"\n')
    cfg = config.load(path, ["sweep.ic.num=7", "sweep.group=contra_m3", "sweep.alpha=[0.5, 2]"])
    assert cfg.network.n_ic == 7 and cfg.data["sweep"]["ic"] == {"num": 7, "seed": 0}
    assert cfg.network.scaled == ("contra_m3",) and cfg.alpha.tolist() == [0.5, 2.0]
    assert "mechanism" not in cfg.data["network"]


def test_pair_rejects_network_keys():
    with pytest.raises(ConfigError, match="seed"):
        config.from_dict({"sweep": {"ic": {"num": 5, "seed": 1}}})
    with pytest.raises(ConfigError, match="networks"):
        config.from_dict({"network": {"reference": "L1"}})


def test_group_scaling_multiplies_only_the_group():
    cfg = hexapod(sweep={"group": "contra_m3", "alpha": [0.0, 0.5, 2.0]})
    net = cfg.network
    base = _tensor_entries(net.tensor(0.5, 1.0))
    for s in cfg.alpha:
        got = _tensor_entries(net.tensor(0.5, s))
        for key, v in base.items():
            contra = key[0] == 3 and key[1][1] == key[2][1]
            assert got.get(key, 0.0) == pytest.approx(v * s if contra else v)


def test_initial_states_depend_on_seed_and_index_only():
    a = hexapod(sweep={"ic": {"num": 10, "seed": 7}}).network.initial_states(-1.0, 1.0)
    b = hexapod(sweep={"ic": {"num": 25, "seed": 7}}).network.initial_states(-1.0, 1.0)
    c = hexapod(sweep={"ic": {"num": 10, "seed": 8}}).network.initial_states(-1.0, 1.0)
    np.testing.assert_array_equal(a[0], b[0][:10])
    np.testing.assert_array_equal(a[1], b[1][:10])
    assert not np.array_equal(a[0], c[0])
    x0, prot0 = b
    assert np.all((x0 >= -1) & (x0 <= 1)) and 0 < prot0.mean() < 1


def test_hexapod_onsets_equal_numpy_baseline():
    """float64 onset steps of all six legs equal the independent numpy implementation, run by
    run, chatter-prone transients included. The baseline builds its own tensor, speeds and
    seeded initial states from the coupling entries (``reference.network_inputs``), so a bug
    in ``Network.tensor``, ``initial_states`` or ``network_grid`` fails here too."""
    cfg = hexapod(sweep={"vbar": [0.15, 0.55, 0.95], "ic": {"num": 6}},
                  integrate={"transient": 30.0, "window": 40.0})  # fmt: skip
    state, params, _ = simulate.network_grid(cfg)
    assert not np.any(params.alpha[:, 3:])  # no M4 / M2T: the baseline's three channels suffice
    n = cfg.n_transient + cfg.n_window
    ours = simulate.onset_steps(state, params, n, max_onsets=200)
    kw = dict(n_transient=cfg.n_transient, n_window=cfg.n_window)
    inputs = ref_network_inputs(cfg)
    assert inputs["ref"] == cfg.network.ref == HEXAPOD_LEGS.index("L3")
    ref = reference.run(**inputs, record_onsets=200, **kw)
    np.testing.assert_array_equal(ours, ref["onsets"])
    stream = simulate.run_chunks(state, params, chunk_size=1000, ref=cfg.network.ref, **kw)
    for name in ("cycles", "undefined", "chatter"):
        np.testing.assert_array_equal(stream[name], ref[name], err_msg=name)
    np.testing.assert_allclose(stream["phase"], ref["phase"], atol=1e-12, equal_nan=True)


@pytest.mark.parametrize("mechanism, alpha", [(1, -0.6), (2, 0.25), (3, 0.5)])
def test_two_leg_network_reproduces_the_pair_preset(mechanism, alpha):
    """A custom two-leg network with one coupling, started where the pair preset starts,
    gives the pair's onset step indices and phases exactly."""
    common = {"sweep": {"vbar": [0.2, 0.5, 0.85]}, "integrate": {"transient": 40.0, "window": 60.0}}
    pair = config.from_dict({**common, "network": {"mechanism": mechanism},
                             "sweep": {**common["sweep"], "alpha": [alpha],
                                       "ic": {"num": 9, "start": ["retraction"]}}})  # fmt: skip
    net = config.from_dict({**common, "network": {
        "preset": "custom", "legs": ["L1", "L2"], "reference": "L1",
        "couplings": [{"mechanism": mechanism, "from": "L1", "to": "L2", "alpha": alpha}]},
        "sweep": {**common["sweep"], "ic": {"num": 9}}})  # fmt: skip
    ps, pp, _ = simulate.pair_grid(pair)
    ns, np_, _ = simulate.network_grid(net)
    assert np_.pattern == pp.pattern
    np.testing.assert_array_equal(np_.alpha[:, :3], pp.alpha)
    np.testing.assert_array_equal(np_.dxr, pp.dxr)
    n = pair.n_transient + pair.n_window
    a = simulate.onset_steps(ps, pp, n, max_onsets=100)
    b = simulate.onset_steps(ps, np_, n, max_onsets=100)  # network params, pair's start
    np.testing.assert_array_equal(a, b)
    kw = dict(n_transient=pair.n_transient, n_window=pair.n_window, chunk_size=100)
    ra, rb = simulate.run_chunks(ps, pp, **kw), simulate.run_chunks(ps, np_, **kw)
    np.testing.assert_array_equal(ra["phase"], rb["phase"])
    # and the network's own random starts, through the cube, agree with the baseline (which
    # draws them itself)
    cube = sweep.run_sweep(net)
    ref = reference.run(**ref_network_inputs(net), n_transient=net.n_transient,
                        n_window=net.n_window)  # fmt: skip
    np.testing.assert_allclose(cube["phase"].values.reshape(-1), ref["phase"][:, 0], atol=1e-12)


def test_same_seed_same_cube_whatever_the_chunking():
    a = sweep.run_sweep(
        hexapod(run={"chunk_size": 7}, integrate={"transient": 30.0, "window": 40.0})
    )
    b = sweep.run_sweep(
        hexapod(run={"chunk_size": 4096}, integrate={"transient": 30.0, "window": 40.0})
    )
    for name in ("phase", "cycles", "undefined", "density", "x0", "v0", "clusters"):
        np.testing.assert_array_equal(a[name].values, b[name].values, err_msg=name)


def test_uncoupled_network_keeps_its_initial_phases():
    """alpha = 0 leaves legs uncoupled: each relative phase stays at the offset of the first
    onsets set by the initial states. Under Euler a leg's cycle takes n or n + 1 steps
    (continuous positions, discrete steps), so the phase jitters by one step: asserted to
    within 1.5 steps per period, and 1 - resultant to within (2 pi / steps)^2 / 2."""
    cfg = hexapod(sweep={"alpha": [0.0], "vbar": [0.37, 0.8], "ic": {"num": 12}},
                  integrate={"transient": 40.0, "window": 60.0})  # fmt: skip
    ds = sweep.run_sweep(cfg)
    state, params, _ = simulate.network_grid(cfg)
    ons = simulate.onset_steps(state, params, cfg.n_transient + cfg.n_window, max_onsets=40)
    ref = cfg.network.ref
    phase = ds["phase"].values.reshape(-1, 5)
    resultant = ds["resultant"].values.reshape(-1, 5)
    for r in range(ons.shape[0]):
        first = {leg: ons[r, leg][ons[r, leg] >= cfg.n_transient][0] for leg in range(6)}
        steps = np.mean(np.diff(ons[r, ref][ons[r, ref] >= 0]))
        want = [((first[k] - first[ref]) / steps) % 1 for k in range(6) if k != ref]
        assert np.all(np.abs(reduce.circ_distance(phase[r], want)) <= 1.5 / steps)
        assert np.all(1 - resultant[r] <= 0.5 * (2 * np.pi / steps) ** 2)


def test_fig2_discussion_phases_at_three_speeds():
    """Done-means of issue 4: with the paper's protocol (100 random ICs, dt = 0.01, 100 s +
    200 s) the median phases of L2, L1 and R3 relative to L3 lie within 0.01 of vbar/(vbar+1),
    2 vbar/(vbar+1) mod 1 and 1/2 at vbar = 0.3, 0.6, 0.9."""
    ds = sweep.run_sweep(hexapod(sweep={"ic": {"num": 100, "seed": 0}}))
    v = ds["vbar"].values
    want = {"L2": v / (v + 1), "L1": np.mod(2 * v / (v + 1), 1), "R3": np.full(3, 0.5)}
    for leg, w in want.items():
        med = ds["phase"].sel(leg=leg).isel(alpha=0).median("ic").values
        assert np.all(np.abs(reduce.circ_distance(med, w)) < 0.01), (leg, med, w)
    assert int(ds["chatter"].sum()) == 0


def test_clusters_counts_separated_groups_on_the_torus():
    ph = np.array([[0.995, 0.2], [0.004, 0.21], [0.5, 0.2], [0.51, 0.2], [0.52, 0.7], [0.3, 0.3]])
    assert reduce.clusters(ph, 0.02) == 4  # {0,1} wrap around 0; {2,3}; {4}; {5}
    assert reduce.clusters(ph, 0.02, min_size=2) == 2
    assert reduce.clusters(ph[:, :1], 0.02) == 3  # first leg alone: {0,1}, {2,3,4}, {5}
    assert reduce.clusters(np.full((4, 2), np.nan), 0.02) == 0


def test_network_cli_sweep_plot_gait_and_errors(tmp_path, capsys):
    from legjax import cli

    cfg = tmp_path / "hex.toml"
    text = '[network]\npreset = "hexapod"\n[sweep]\nvbar = [0.5, 0.8]\nic = {num = 6, seed = 1}\n'
    cfg.write_text(text + "[integrate]\ntransient = 30.0\nwindow = 40.0\n")
    out = tmp_path / "hex.nc"
    assert cli.main(["sweep", str(cfg), "-o", str(out), "-q"]) == 0
    ds = __import__("legjax").open_cube(out)
    assert ds["phase"].dims == ("alpha", "vbar", "ic", "leg")
    assert ds["density"].dims == ("alpha", "vbar", "leg", "phi")
    assert ds.attrs["reference_leg"] == "L3" and "couplings" in ds.attrs["network_toml"]
    assert (
        config.from_dict(__import__("tomllib").loads(ds.attrs["config"])).hash()
        == (ds.attrs["config_hash"])
    )  # the stored config rebuilds the same network
    np.testing.assert_allclose(ds["density"].sum("phi") * ds.attrs["bin_width"], 1.0)
    assert cli.main(["plot", str(out), "-o", str(tmp_path / "hex.png")]) == 0
    assert (tmp_path / "hex.png").stat().st_size > 10_000
    gait_png = tmp_path / "gait.png"
    assert cli.main(["figure", "gait", str(cfg), "--vbar", "0.5", "-o", str(gait_png)]) == 0
    assert gait_png.stat().st_size > 5_000
    capsys.readouterr()
    bad = tmp_path / "bad.toml"
    entry = '{mechanism = 1, from = "L3", to = "L4", alpha = -0.6}'
    bad.write_text(f'[network]\npreset = "hexapod"\ncouplings = [{entry}]\n')
    assert cli.main(["sweep", str(bad), "-q"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "L4" in err and "Traceback" not in err


def test_fig2_cross_body_multistability():
    """The paper (Sect. 2): three distinct cross-body phase relationships for vbar ~ 0.75-0.8,
    two for ~ 0.8-0.9, one elsewhere. legjax finds exactly that with the Fig. 2 protocol
    (single-linkage clusters within 0.005 to 0.03 cycles, any size), and the same counts
    at dt = 0.005 and 0.0025 (docs/network.md), so they are dynamics, not Euler artefacts."""
    ds = sweep.run_sweep(hexapod(sweep={"vbar": [0.6, 0.78, 0.85, 0.95], "ic": {"num": 100}}))
    # The expected counts are the paper's (one, three, two, one at these speeds). The cube's
    # count uses a tunable link tolerance (0.02) and least size (2): the same counts must come
    # out over a 6-fold range of tolerances and for either least size, so the groups are
    # separated by more than 0.03 cycles and each is linked at 0.005 (not a tuned value).
    assert ds["clusters"].isel(alpha=0).values.tolist() == [1, 3, 2, 1]
    ph = ds["phase"].isel(alpha=0).values  # (vbar, ic, leg)
    for tol in (0.005, 0.01, 0.02, 0.03):
        for least in (1, 2):
            assert [int(reduce.clusters(p, tol, least)) for p in ph] == [1, 3, 2, 1], tol
    r3 = ds["phase"].sel(leg="R3", vbar=0.85).isel(alpha=0).values
    assert np.all(np.abs(r3 - 0.5) > 0.02) and 0.2 < np.mean(r3 > 0.5) < 0.8  # two states


def test_theory_rejects_networks_with_one_line(tmp_path, capsys):
    from legjax import cli

    path = tmp_path / "hex.toml"
    path.write_text('[network]\npreset = "hexapod"\n')
    assert cli.main(["theory", str(path), "-q", "-o", str(tmp_path / "t.nc")]) == 2
    err = capsys.readouterr().err
    assert "pair preset only" in err and err.count("\n") == 1
    assert not (tmp_path / "t.nc").exists()
