"""Config validation: every problem names its key; warnings for exploratory values."""

import pytest

from legjax import config
from legjax.config import ConfigError


def test_defaults_are_the_papers_protocol():
    cfg = config.from_dict({})
    assert (cfg.iaep, cfg.ipep, cfg.vp, cfg.c, cfg.dt) == (1.0, -1.0, 1.0, 0.1, 0.01)
    assert (cfg.n_transient, cfg.n_window, len(cfg.vbar), len(cfg.x0)) == (5000, 10000, 50, 200)
    assert cfg.x0[0] == -1.0 and cfg.x0[-1] == 1.0 and cfg.bin_width == 0.0075


@pytest.mark.parametrize(
    "data, key",
    [
        ({"sweep": {"vbarr": [0.5]}}, "sweep.vbarr"),
        ({"integrat": {}}, "integrat"),
        ({"integrate": {"dt": "0.01"}}, "integrate.dt"),
        ({"integrate": {"method": "rk4"}}, "integrate.method"),
        ({"integrate": {"method": "exact", "max_events": 0}}, "integrate.max_events"),
        ({"integrate": {"dtype": "float16"}}, "integrate.dtype"),
        ({"sweep": {"vbar": [0.0, 0.5]}}, "sweep.vbar"),
        ({"sweep": {"vbar": {"start": 0.1, "stop": 1.0}}}, "sweep.vbar"),
        ({"sweep": {"ic": {"num": 0}}}, "sweep.ic.num"),
        ({"sweep": {"ic": {"start": ["retraction", "swing"]}}}, "sweep.ic.start"),
        ({"network": {"mechanism": 4}}, "network.mechanism"),
        ({"network": {"preset": "octopod"}}, "network.preset"),
        ({"integrate": {"window": 10.0}}, "integrate.window"),
        ({"integrate": {"transient": 5.0}}, "integrate.transient"),
        ({"integrate": {"window": 100.005}}, "integrate.window"),
        ({"network": {"mechanism": 2}, "sweep": {"alpha": [0.2]}, "integrate": {"dt": 0.1}},
         "integrate.dt"),
        ({"reduce": {"bin_width": 0.0}}, "reduce.bin_width"),
        ({"model": {"c": 1.5}}, "model.c"),
        ({"run": {"chunk_size": 0}}, "run.chunk_size"),
    ],
)  # fmt: skip
def test_bad_values_name_their_key(data, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        config.from_dict(data)


def test_wrong_sign_of_alpha_warns_but_runs():
    with pytest.warns(UserWarning, match="sweep.alpha"):
        cfg = config.from_dict({"network": {"mechanism": 3}, "sweep": {"alpha": [-0.2]}})
    assert cfg.alpha[0] == -0.2


def test_load_with_overrides(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text("[network]\nmechanism = 2\n[sweep]\nalpha = [0.25]\n")
    cfg = config.load(p, ["sweep.vbar.num=10", "sweep.alpha=[0.1, 0.2]", "output.path=out/x.nc"])
    assert len(cfg.vbar) == 10 and list(cfg.alpha) == [0.1, 0.2] and cfg.path == "out/x.nc"
    assert 'path = "out/x.nc"' in cfg.toml()
    with pytest.raises(ConfigError, match="sweep.vbarr"):
        config.load(p, ["sweep.vbarr=3"])
    with pytest.raises(ConfigError, match="KEY=VALUE"):
        config.load(p, ["sweep.vbar"])


def test_unreadable_files(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        config.load(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[sweep\nvbar = 1")
    with pytest.raises(ConfigError, match="malformed TOML"):
        config.load(bad)


def test_hash_ignores_output_path_only():
    a = config.from_dict({"output": {"path": "a.nc"}})
    b = config.from_dict({"output": {"path": "b.nc"}})
    c = config.from_dict({"integrate": {"dt": 0.005}})
    assert a.hash() == b.hash() != c.hash()


def test_shipped_configs_load():
    from pathlib import Path

    root = Path(__file__).parent.parent / "configs"
    names = {p.stem for p in root.glob("*.toml")}
    assert {"quickstart", "fig4b", "fig4c", "fig5", "fig6"} <= names
    for p in root.glob("*.toml"):
        if p.stem.startswith("chart_"):  # parameter charts have their own loader
            from legjax.theory import chart

            assert chart.load_chart_config(p).mechanism == int(p.stem[-1])
        else:
            config.load(p)
    assert config.load(root / "fig6.toml").n_window == 20000
