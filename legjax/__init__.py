"""legjax: the distributed model of insect leg coordination (Cruse's mechanisms) as analysed
by Calvitti & Beer (Biol. Cybern. 2000), in JAX.

Importing legjax changes no global state: float64, the default precision of every sweep
(``integrate.dtype = "float32"`` selects single precision per sweep), is switched on only
inside legjax's own calls (``legjax.engine.backend.float64``), which return numpy arrays.
The ``legjax`` command gives XLA one CPU device per core; in Python call
``legjax.use_cpu_devices()`` right after the import, before any JAX computation.
"""

from legjax._version import __version__ as __version__
from legjax.config import Config as Config
from legjax.config import ConfigError as ConfigError
from legjax.config import load as load_config  # noqa: F401
from legjax.cube.io import open_cube as open_cube
from legjax.cube.io import write_cube as write_cube
from legjax.engine.backend import use_cpu_devices as use_cpu_devices
from legjax.sweep import run_sweep as run_sweep
