"""Run code in a Python process of its own with JAX's x64 off (its default), for the
tests of the compiled path in float32: the test session itself may have turned x64 on."""

import os
import subprocess
import sys


def run_float32(code: str, timeout: float = 300) -> str:
    """The standard output of ``python -c code`` with ``JAX_ENABLE_X64=0`` on the CPU; the
    process must succeed (its standard error is the assertion's message)."""
    env = dict(os.environ, JAX_ENABLE_X64="0", JAX_PLATFORMS="cpu")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=timeout)
    assert out.returncode == 0, out.stderr
    return out.stdout
