"""legjax: the distributed model of insect leg coordination (Cruse's mechanisms) as analysed
by Calvitti & Beer (Biol. Cybern. 2000), in JAX.

Importing legjax enables ``jax_enable_x64``: float64 is the default precision of every sweep
(``integrate.dtype = "float32"`` selects single precision per sweep).
"""

import os as _os
import sys as _sys

# One XLA host device per core, so a sweep shards its runs over every core (XLA's CPU client
# otherwise runs one device). Only possible before jax is first imported; LEGJAX_CPU_DEVICES
# overrides the count (1 disables it).
if "jax" not in _sys.modules and "host_platform_device_count" not in _os.environ.get(
    "XLA_FLAGS", ""
):
    _n = _os.environ.get("LEGJAX_CPU_DEVICES") or str(_os.cpu_count() or 1)
    _os.environ["XLA_FLAGS"] = (
        _os.environ.get("XLA_FLAGS", "") + f" --xla_force_host_platform_device_count={_n}"
    ).strip()

import jax as _jax  # noqa: E402

_jax.config.update("jax_enable_x64", True)

from legjax._version import __version__ as __version__  # noqa: E402
from legjax.config import Config as Config  # noqa: E402
from legjax.config import ConfigError as ConfigError  # noqa: E402
from legjax.config import load as load_config  # noqa: E402, F401
from legjax.cube.io import open_cube as open_cube  # noqa: E402
from legjax.cube.io import write_cube as write_cube  # noqa: E402
from legjax.sweep import run_sweep as run_sweep  # noqa: E402
