"""lieflow's persistent compile cache (lieflow.jax_runtime): a second process reuses the
first one's compile, with the same numbers; the opt-outs leave the directory alone; a
directory the user configured is the one used.

Each case runs fresh Python processes (the cache is per process until written to disk), on
directories of pytest's tmp_path, so nothing here touches the user's own cache.
"""

import json
import os
import subprocess
import sys

import pytest

pytest.importorskip("jax")

#: One fixed-step and one adaptive compiled solve of Example 23 in a fresh process; prints
#: the cache events JAX recorded (jax.monitoring), the compile directory in use and the
#: numbers of both solves, as exact hexadecimal floats.
SCRIPT = r"""
import json, sys
import jax
events = {}
jax.monitoring.register_event_listener(
    lambda name, **kw: events.__setitem__(name, events.get(name, 0) + 1))
jax.config.update("jax_enable_x64", True)
import lieflow as lf
from lieflow import jax_runtime
from lieflow.examples import example23
if sys.argv[1] == "off":
    jax_runtime.compile_cache(False)
fixed = lf.solve(example23.generator, example23.Y0, (0.0, 1.0), h=0.05, method="rkmk4",
                 action=example23.ACTION, backend="jax")
adaptive = lf.solve(example23.generator, example23.Y0, (0.0, 1.0), method="rkmk45",
                    rtol=1e-9, atol=1e-9, action=example23.ACTION, backend="jax")
print(json.dumps({
    "hits": events.get("/jax/compilation_cache/cache_hits", 0),
    "requests": events.get("/jax/compilation_cache/compile_requests_use_cache", 0),
    "dir": jax.config.jax_compilation_cache_dir,
    "y": [float(v).hex() for sol in (fixed, adaptive) for v in jax.numpy.ravel(sol.y)],
}))
"""


def run(tmp_path, env, mode="on"):
    """The script's report, in a process with ``env`` added to a clean environment."""
    base = {k: v for k, v in os.environ.items()
            if k not in ("LIEFLOW_JAX_CACHE", "JAX_COMPILATION_CACHE_DIR", "XDG_CACHE_HOME")}
    src = os.path.join(os.path.dirname(__file__), os.pardir, "src")
    base["PYTHONPATH"] = os.pathsep.join([os.path.abspath(src), base.get("PYTHONPATH", "")])
    base["JAX_PLATFORMS"] = "cpu"
    out = subprocess.run([sys.executable, "-c", SCRIPT, mode], env={**base, **env},
                         capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def files(directory):
    return sorted(p.name for p in directory.rglob("*") if p.is_file()) if directory.exists() \
        else []


def test_second_process_hits_the_default_cache_with_the_same_numbers(tmp_path):
    env = {"XDG_CACHE_HOME": str(tmp_path / "xdg")}
    first = run(tmp_path, env)
    cache = tmp_path / "xdg" / "lieflow" / "jax"
    assert first["dir"] == str(cache)
    written = files(cache)
    # the solvers' functions (fixed: the scan "run"; adaptive: "start" and "advance") were
    # written, although each compiles in well under JAX's one-second threshold
    assert first["hits"] == 0
    assert {"jit_run", "jit_start", "jit_advance"} <= {name.split("-")[0] for name in written}
    second = run(tmp_path, env)
    # the second process read them instead of compiling, and wrote none of them again (JAX
    # itself may write a small helper, e.g. jit_unstack, whose compile passed its one-second
    # threshold on a busy machine in one process and not in the other)
    solvers = {"jit_run", "jit_start", "jit_advance"}

    def of_solvers(names):
        return [name for name in names if name.split("-")[0] in solvers]

    assert second["hits"] >= 3 and of_solvers(files(cache)) == of_solvers(written)
    assert second["y"] == first["y"]  # bit for bit: the same executables ran


@pytest.mark.slow
def test_environment_variable_chooses_the_directory(tmp_path):
    mine = tmp_path / "mine"
    first = run(tmp_path, {"LIEFLOW_JAX_CACHE": str(mine), "XDG_CACHE_HOME": str(tmp_path / "x")})
    assert first["dir"] == str(mine) and files(mine) and not (tmp_path / "x").exists()


@pytest.mark.slow
@pytest.mark.parametrize("how", ["environment", "function"])
def test_opt_out_leaves_the_directory_untouched(tmp_path, how):
    env = {"XDG_CACHE_HOME": str(tmp_path / "xdg")}
    if how == "environment":
        env["LIEFLOW_JAX_CACHE"] = "0"
    report = run(tmp_path, env, mode="off" if how == "function" else "on")
    assert report["dir"] is None and report["hits"] == 0
    assert not (tmp_path / "xdg").exists()


@pytest.mark.slow
def test_a_directory_the_user_configured_is_respected(tmp_path):
    theirs = tmp_path / "theirs"
    env = {"JAX_COMPILATION_CACHE_DIR": str(theirs), "XDG_CACHE_HOME": str(tmp_path / "xdg")}
    first = run(tmp_path, env)
    assert first["dir"] == str(theirs) and files(theirs)  # lieflow's solvers cached there
    assert not (tmp_path / "xdg").exists()
    assert run(tmp_path, env)["hits"] >= 3
