"""Shared pytest configuration: the ``slow`` marker.

``pytest -m "not slow"`` is the development loop (about a minute on two cores);
plain ``pytest`` (``make test``) runs everything.
"""


def pytest_configure(config):
    config.addinivalue_line(
        "markers", "slow: heavy test (seconds or more each); deselect with -m \"not slow\"")
