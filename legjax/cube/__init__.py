"""Cubes: circular reducers and densities (``reduce``), the xarray cube and its NetCDF file
(``io``), the resumable chunk store (``store``) and distances between cubes (``compare``).

Imports the engines and the config below it; never theory, plotting or the CLI.
"""
