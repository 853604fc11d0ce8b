"""Engines: the Euler step (``model``, eqs. 1-5), the batched Euler sweep (``simulate``), the
exact event-driven engine (``exact``) and the independent numpy baseline (``reference``).

Imports only ``legjax.config`` / ``legjax.network`` below it; never xarray, plotting or the CLI.
"""
