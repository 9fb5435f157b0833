"""lieflow's benchmarks: run each as ``python -m benchmarks.NAME [--quick]`` from the
repository root (see ``benchmarks/README.md``); :mod:`benchmarks._harness` holds what
they share."""
