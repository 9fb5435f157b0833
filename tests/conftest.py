"""Shared pytest configuration: the ``slow`` marker, and a compile cache of the run's own.

``pytest -m "not slow"`` is the development loop (about a minute on two cores);
plain ``pytest`` (``make test``) runs everything. lieflow's persistent JAX compile cache
(``lieflow.jax_runtime``) goes to a temporary directory for the run, shared with the
subprocesses the tests start, so the tests never write to the user's cache (a directory
set in ``LIEFLOW_JAX_CACHE`` beforehand is kept).
"""

import os
import tempfile


def pytest_configure(config):
    config.addinivalue_line(
        "markers", "slow: heavy test (seconds or more each); deselect with -m \"not slow\"")
    if "LIEFLOW_JAX_CACHE" not in os.environ:
        os.environ["LIEFLOW_JAX_CACHE"] = tempfile.mkdtemp(prefix="lieflow-test-jax-cache-")
