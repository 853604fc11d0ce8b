"""The numpy baseline's own input builders (legjax.engine.reference): they must give the JAX
side's grids bit for bit, built independently (grid order, tensor, speeds, seeded starts), and
refuse what the baseline cannot run."""

import numpy as np
import pytest
from conftest import ref_network_inputs, ref_pair_inputs, small_cfg

from legjax import config
from legjax.engine import reference, simulate


def test_pair_grid_inputs_equal_the_pair_grid_bit_for_bit():
    """Two implementations of the pair grid (C order over start, alpha, vbar, ic) agree in
    every float, so the onset comparisons of test_simulate compare the same runs."""
    cfg = small_cfg(network={"mechanism": 2}, sweep={"alpha": [0.1, 0.25], "ic": {"num": 5}})
    state, params, shape = simulate.pair_grid(cfg)
    ref = ref_pair_inputs(cfg)
    assert ref["x0"].shape == (int(np.prod(shape)), 2)
    for name, ours in (("x0", state.x), ("prot0", state.prot), ("dxp", params.dxp),
                       ("dxr", params.dxr), ("alpha", params.alpha)):  # fmt: skip
        np.testing.assert_array_equal(ref[name], ours, err_msg=name)


def test_network_inputs_equal_the_network_grid_with_groups_and_velocity_gain():
    """A network with a scaled group, an unscaled entry and an M3 "velocity" gain: the
    baseline's tensor (from the entries as written) equals ``Network.tensor`` per run, and its
    seeded starts and speeds equal ``network_grid``'s."""
    cfg = config.from_dict({
        "network": {"preset": "custom", "legs": ["A", "B", "C"], "reference": "B",
                    "couplings": [
                        {"mechanism": 1, "from": "A", "to": "B", "alpha": -0.6, "group": "g"},
                        {"mechanism": 2, "from": "B", "to": "C", "alpha": 0.3},
                        {"mechanism": 3, "from": "C", "to": "A", "alpha": 0.7,
                         "variant": "velocity", "vbar_ref": 0.6}]},
        "sweep": {"vbar": [0.3, 0.75], "alpha": [0.5, 1.5], "group": ["g", "m3"],
                  "ic": {"num": 4, "seed": 9}},
    })  # fmt: skip
    state, params, _ = simulate.network_grid(cfg)
    ref = ref_network_inputs(cfg)
    assert ref["ref"] == 1
    for name, ours in (("x0", state.x), ("prot0", state.prot), ("dxp", params.dxp),
                       ("dxr", params.dxr), ("alpha", params.alpha[:, :3])):  # fmt: skip
        np.testing.assert_array_equal(ref[name], ours, err_msg=name)
    assert np.any(ref["alpha"][:, 1, 1, 2] == 0.3) and np.unique(ref["alpha"][:, 2, 2, 0]).size == 4


def test_network_inputs_refuse_channels_the_baseline_lacks():
    for entry in ({"mechanism": 4, "from": "A", "to": "B", "alpha": 1.0},
                  {"mechanism": 2, "from": "A", "to": "B", "alpha": 0.2, "variant": "duration",
                   "duration": 0.1}):  # fmt: skip
        with pytest.raises(ValueError, match="M1-M3"):
            reference.network_inputs(["A", "B"], [entry], [0.5], [1.0], n_ic=1, seed=0,
                                     reference="A")  # fmt: skip
