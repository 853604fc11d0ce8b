#!/usr/bin/env bash
# The GPU run, ready to go (issue 16): timings of the Fig. 4B, Fig. 2 and dense workloads
# (Euler f64 and f32, exact f64) on the default JAX backend, one table, then a reduced-grid
# check that the backend's per-run results equal the CPU's. Under 5 minutes on one H100.
#   bash benchmarks/gpu.sh [--scale S] [--check-scale C] [--json rows.json]
# On a CPU-only machine: JAX_PLATFORMS=cpu bash benchmarks/gpu.sh --scale 0.01 --check-scale 0.01
set -euo pipefail
cd "$(dirname "$0")/.."
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"
python -c "import jax; print('jax', jax.__version__, jax.devices())"
exec timeout 290 python benchmarks/gpu.py "$@"
