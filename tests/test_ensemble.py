"""lieflow.solve_ensemble: many trajectories at once, NumPy (broadcast) and JAX (vmap)."""

import os
import subprocess
import sys

import numpy as np
import pytest

import lieflow as lf
from lieflow._backend import namespace
from lieflow.ensemble import solve_ensemble
from lieflow.examples import example23
from lieflow.methods import METHODS

from group_list import GROUPS
from problems import PROBLEMS, entrywise

ACTION = example23.ACTION


def ex23_batched(t, y):
    """Example 23 for a point or a batch, NumPy or JAX (``...`` indexing, ``namespace``)."""
    xp = namespace(y)
    yt = xp.swapaxes(y, -1, -2)
    A = 3.0 * xp.sin(y - yt)
    X = A @ y + yt @ A
    return xp.stack([X[..., 2, 1], X[..., 0, 2], X[..., 1, 0]], axis=-1)


def scaled(t, y, args):
    """Example 23 times a per-trajectory gain (args: (N,) on NumPy, a scalar under vmap)."""
    xp = namespace(y, args)
    return xp.asarray(args)[..., None] * ex23_batched(t, y)


INERTIA = np.array([2.0, 1.0, 2.0 / 3.0])


def sphere_batched(t, m):
    xp = namespace(m)
    forcing = xp.stack([0.0 * t, 1.5 * xp.cos(2 * t), 0.5 * t])
    return -m / INERTIA + forcing


def random_rotations(n, seed=0):
    return lf.SO3.exp(np.random.default_rng(seed).normal(size=(n, 3)))


def loop(generator, y0s, t_span, h, method, action=ACTION):
    """The same trajectories one by one with lf.solve, stacked as (time, N, ...)."""
    sols = [lf.solve(generator, y0, t_span, h=h, method=method, action=action) for y0 in y0s]
    return sols[0].t, np.stack([s.y for s in sols], axis=1)


def test_batched_generators_equal_the_shipped_ones():
    R = random_rotations(4)
    np.testing.assert_allclose(ex23_batched(0.3, R), [example23.generator(0.3, r) for r in R],
                               atol=1e-15)
    m = np.array([[0.6, 0.0, 0.8], [0.0, 1.0, 0.0]])
    np.testing.assert_allclose(sphere_batched(0.7, m),
                               [PROBLEMS["sphere"].generator(0.7, v) for v in m], atol=1e-15)


@pytest.mark.parametrize("method", sorted(METHODS))
def test_numpy_ensemble_equals_a_loop(method):
    R0s = random_rotations(6)
    t, ref = loop(example23.generator, R0s, (0.0, 1.0), 0.07, method)
    ens = solve_ensemble(ex23_batched, R0s, (0.0, 1.0), h=0.07, method=method, action=ACTION)
    assert ens.success and ens.status == 0, ens.message
    assert ens.y.shape == (len(ens.t), 6, 3, 3) == ref.shape
    np.testing.assert_array_equal(ens.t, t)
    np.testing.assert_allclose(ens.y, ref, rtol=0, atol=1e-13)


#: Generators computed entry by entry, so that a batch and one point get the same numbers:
#: what makes an ensemble's trajectories and their single solves comparable bit for bit.
ENTRYWISE = {
    "SO3": (lf.SO3, lambda t, y: np.sin(3.0 * y[..., 0, :]) + np.cos(t) * y[..., :, 2]),
    "SE3": (lf.SE3, lambda t, y: np.concatenate(
        [np.sin(y[..., :3, 3]), np.cos(t) * y[..., 0, :3] + 0.3], axis=-1)),
    "S3": (lf.S3, lambda t, q: np.sin(2.0 * q[..., 1:]) + np.cos(t) * q[..., :1]),
}


@pytest.mark.parametrize("group", sorted(ENTRYWISE))
@pytest.mark.parametrize("method", sorted(METHODS))
def test_numpy_ensemble_equals_single_solves_bit_for_bit(method, group):
    # one point and a batch run the same arithmetic (the float paths of one point are
    # the array path's operations; tests/test_fast_paths.py), so each trajectory of a
    # NumPy ensemble is its single solve exactly; before the coefficients' float path
    # summed the whole series, cf4 on SO(3) differed by 1.1e-16
    G, generator = ENTRYWISE[group]
    action = lf.LeftAction(G)
    y0s = G.exp(np.random.default_rng(3).normal(size=(4, G.dim)))
    ens = solve_ensemble(generator, y0s, (0.0, 2.0), h=0.05, method=method, action=action,
                         workers=1)
    for i in range(len(y0s)):
        single = lf.solve(generator, y0s[i], (0.0, 2.0), h=0.05, method=method, action=action)
        np.testing.assert_array_equal(ens.y[:, i], single.y)


@pytest.mark.parametrize("side", ["left", "right"])
@pytest.mark.parametrize("method", ["cf4", "rkmk87"])
@pytest.mark.parametrize("case", GROUPS, ids=lambda c: c.id)
def test_numpy_ensemble_equals_single_solves_on_every_group(case, method, side):
    # the same on every group of the suite (matrix groups through expm, products,
    # semidirect products, groups stored as vectors), for both actions
    G = case.group
    action = lf.LeftAction(G) if side == "left" else lf.RightAction(G)
    y0s = G.exp(0.5 * np.random.default_rng(3).normal(size=(3, G.dim)))
    ens = solve_ensemble(entrywise(G), y0s, (0.0, 1.0), h=0.1, method=method, action=action,
                         workers=1)
    for i in range(len(y0s)):
        single = lf.solve(entrywise(G), y0s[i], (0.0, 1.0), h=0.1, method=method, action=action)
        np.testing.assert_array_equal(ens.y[:, i], single.y)


def test_numpy_ensemble_of_vectors_and_parameters():
    m0 = np.array([[np.cos(1.1), 0.0, np.sin(1.1)], [0.0, 0.6, 0.8], [1.0, 0.0, 0.0]])
    # three vectors of S^2, not one rotation: said so, since the shape is a rotation's
    ens = solve_ensemble(sphere_batched, m0, (0.0, 2.0), n_steps=40, method="rkmk4_opt",
                         action=lf.LeftAction(lf.SO3), points="vectors")
    t, ref = loop(PROBLEMS["sphere"].generator, m0, (0.0, 2.0), 0.05, "rkmk4_opt",
                  lf.LeftAction(lf.SO3))
    np.testing.assert_allclose(ens.y, ref, atol=1e-13)
    np.testing.assert_allclose(np.linalg.norm(ens.y, axis=-1), 1.0, atol=1e-14)
    # one initial value, many parameter sets
    gains = np.array([0.5, 1.0, 2.0])
    R0 = np.broadcast_to(example23.Y0, (3, 3, 3))
    ens = solve_ensemble(scaled, R0, (0.0, 1.0), h=0.1, action=ACTION, args=gains, save="final")
    assert ens.t.tolist() == [0.0, 1.0] and ens.y.shape == (2, 3, 3, 3)
    for k, gain in enumerate(gains):
        ref = lf.solve(lambda t, y: gain * example23.generator(t, y), example23.Y0, (0, 1), h=0.1,
                       action=ACTION)
        np.testing.assert_allclose(ens.y[-1, k], ref.y[-1], atol=1e-13)


def test_bad_input():
    R0s = random_rotations(3)
    with pytest.raises(ValueError, match="backend"):
        solve_ensemble(ex23_batched, R0s, (0, 1), h=0.1, action=ACTION, backend="torch")
    with pytest.raises(ValueError, match="exactly one of h"):
        solve_ensemble(ex23_batched, R0s, (0, 1), action=ACTION)
    with pytest.raises(ValueError, match="leading trajectory axis"):
        solve_ensemble(ex23_batched, np.ones(3), (0, 1), h=0.1, action=ACTION)
    with pytest.raises(ValueError, match="shape"):
        solve_ensemble(ex23_batched, np.ones((3, 4, 4)), (0, 1), h=0.1, action=ACTION)
    bad = R0s.copy()
    bad[1, 0, 0] += 0.1
    with pytest.raises(ValueError, match=r"y0s\[1\] is not an element"):
        solve_ensemble(ex23_batched, bad, (0, 1), h=0.1, action=ACTION)
    with pytest.raises(ValueError, match="save"):
        solve_ensemble(ex23_batched, R0s, (0, 1), h=0.1, action=ACTION, save="some")


def test_numpy_ensemble_loses_only_the_failing_trajectory():
    def gen(t, y, k):  # trajectory 2 (k: the trajectories' numbers) goes NaN from t = 0.35
        xi = np.tile([0.0, 0.0, 1.0], (y.shape[0], 1))
        xi[(k == 2) & (t >= 0.35)] = np.nan
        return xi

    R0s = random_rotations(4)
    kw = dict(h=0.1, method="lie_euler", action=ACTION)
    ens = solve_ensemble(gen, R0s, (0, 1), args=np.arange(4), **kw)
    assert not ens.success and ens.status == -1
    assert "1 of 4 trajectories (first: index 2)" in ens.message
    assert "in the step from t = 0.4" in ens.message and "the others ran to t1" in ens.message
    # trajectory 2 is NaN after its failing step (from t = 0.5 on), the others reach t1 and
    # equal the run without it
    assert len(ens.t) == 11 and np.isnan(ens.y[5:, 2]).all() and np.isfinite(ens.y[:5]).all()
    healthy = solve_ensemble(gen, R0s[[0, 1, 3]], (0, 1), args=np.array([0, 1, 3]), **kw)
    np.testing.assert_array_equal(ens.y[:, [0, 1, 3]], healthy.y)
    assert [f.indices.tolist() for f in ens.failures] == [[2]]
    # in chunks the same numbers, the same failures, whatever the split
    split = solve_ensemble(gen, R0s, (0, 1), args=np.arange(4), chunk_size=3, workers=1, **kw)
    np.testing.assert_array_equal(split.y, ens.y)
    assert [f.indices.tolist() for f in split.failures] == [[2]]


def test_a_raising_generator_ends_its_batch():
    def gen(t, y):
        if t >= 0.35:
            raise RuntimeError("lost the wind table")
        return np.tile([0.0, 0.0, 1.0], (y.shape[0], 1))

    ens = solve_ensemble(gen, random_rotations(4), (0, 1), h=0.1, method="lie_euler", action=ACTION)
    assert not ens.success and "lost the wind table" in ens.message and "t = 0.4" in ens.message
    assert len(ens.t) == 5 and np.isfinite(ens.y).all()
    assert [f.indices.tolist() for f in ens.failures] == [[0, 1, 2, 3]]


def test_args_need_one_row_per_trajectory():
    def gen(t, y, k):
        return np.tile([0.0, 0.0, 1.0], (y.shape[0], 1)) * k[:, None]

    for rows in (3, 5):
        with pytest.raises(ValueError, match=r"one row per trajectory \(4"):
            solve_ensemble(gen, random_rotations(4), (0, 1), h=0.1, action=ACTION,
                           args=np.ones(rows))
    # the same through a pytree args_axis, and a prefix naming a key args lacks (a typo,
    # which jax.vmap refuses too) is not taken as "shared"
    with pytest.raises(ValueError, match=r"args\['k'\] has shape \(3,\).*one row per"):
        solve_ensemble(lambda t, y, p: gen(t, y, p["k"]), random_rotations(4), (0, 1), h=0.1,
                       action=ACTION, args={"k": np.ones(3)}, args_axis={"k": 0})
    with pytest.raises(ValueError, match=r"not a prefix of args \(it has no \['h'\]\)"):
        solve_ensemble(lambda t, y, p: gen(t, y, p["k"]), random_rotations(4), (0, 1), h=0.1,
                       action=ACTION, args={"k": np.ones(4)}, args_axis={"h": 0})
    with pytest.raises(ValueError, match=r"along axis 1"):
        solve_ensemble(gen, random_rotations(4), (0, 1), h=0.1, action=ACTION, args=np.ones(4),
                       args_axis=1)


def test_import_lieflow_does_not_import_jax():
    code = ("import sys, numpy as np, lieflow as lf\n"
            "from lieflow.ensemble import solve_ensemble\n"
            "from lieflow import compiled, jax_runtime\n"
            "R = lf.SO3.exp(np.zeros((2, 3)))\n"
            "e = solve_ensemble(lambda t, y: np.ones((2, 3)), R, (0, 1), h=0.5, action=lf.LeftAction(lf.SO3))\n"
            "assert e.success\n"
            "assert not any(m == 'jax' or m.startswith('jax.') for m in sys.modules), 'jax imported'\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                         env=dict(os.environ))
    assert out.returncode == 0, out.stderr


# --- the JAX backend ------------------------------------------------------------------


@pytest.fixture(scope="module")
def jax():
    jax = pytest.importorskip("jax")
    from lieflow import jax_runtime

    jax_runtime.setup()
    return jax


@pytest.mark.parametrize("method", ["rkmk4", "rkmk4_opt", "cg3", "cf4", "rk4", "rkmk45"])
@pytest.mark.slow
def test_jax_ensemble_equals_numpy_ensemble(jax, method):
    R0s = random_rotations(5, seed=2)
    kw = dict(h=0.07, method=method, action=ACTION)
    ref = solve_ensemble(ex23_batched, R0s, (0.0, 1.0), **kw)
    ens = solve_ensemble(ex23_batched, R0s, (0.0, 1.0), backend="jax", **kw)
    assert ens.success and ens.backend == "jax" and type(ens.y).__module__.startswith("jax")
    assert ens.y.shape == ref.y.shape == (len(ref.t), 5, 3, 3) and ens.nfev == ref.nfev
    np.testing.assert_allclose(np.asarray(ens.t), ref.t, rtol=0, atol=0)
    np.testing.assert_allclose(np.asarray(ens.y), ref.y, rtol=0, atol=1e-12)
    for block in (64, 2):  # one block; three blocks of two, the last padded
        final = solve_ensemble(ex23_batched, R0s, (0.0, 1.0), backend="jax", save="final",
                               block=block, **kw)
        np.testing.assert_allclose(np.asarray(final.y[-1]), ref.y[-1], rtol=0, atol=1e-12)
        assert final.y.shape == (2, 5, 3, 3)


@pytest.mark.slow
def test_jax_ensemble_with_parameters(jax):
    jnp = jax.numpy
    gains = np.array([0.5, 1.0, 2.0, 3.0])
    R0s = random_rotations(4, seed=5)
    ref = solve_ensemble(scaled, R0s, (0.0, 1.0), n_steps=12, action=ACTION, args=gains)
    ens = solve_ensemble(scaled, R0s, (0.0, 1.0), n_steps=12, action=ACTION, args=gains,
                         backend="jax")
    np.testing.assert_allclose(np.asarray(ens.y), ref.y, atol=1e-12)
    # a pytree of parameters: batched gain, shared offset (args_axis as vmap's in_axes)

    def gen(t, y, p):
        return p["gain"] * ex23_batched(t, y) + p["offset"]

    params = {"gain": jnp.asarray(gains), "offset": jnp.asarray([0.1, 0.0, -0.2])}
    ens = solve_ensemble(gen, R0s, (0.0, 1.0), n_steps=12, action=ACTION, args=params,
                         args_axis={"gain": 0, "offset": None}, backend="jax", save="final")
    for k in range(4):
        r = lf.solve(lambda t, y: gains[k] * example23.generator(t, y) + np.array([0.1, 0.0, -0.2]),
                     R0s[k], (0, 1), h=1 / 12, action=ACTION)
        np.testing.assert_allclose(np.asarray(ens.y[-1, k]), r.y[-1], atol=1e-12)


#: groups of the suite for the batch-last layout: matrices, quaternion vectors, a block
#: group, a product of vectors, a semidirect product, a planar group
LAYOUT_GROUPS = [c.group for c in GROUPS if c.id in (
    "SO(3)", "S3", "SE_2(3)", "S3 x R^3 (vectors)", "SE(3) x| se(3) (left)", "SE(2)")]


@pytest.mark.slow
@pytest.mark.parametrize("group", LAYOUT_GROUPS, ids=lambda g: g.name)
def test_jax_ensemble_equals_single_compiled_solves(jax, group):
    """The compiled ensemble runs its trajectories with the batch as the last axis; each
    must be the single compiled solve of the same trajectory, to round-off (1e-13: the
    same arithmetic, which XLA may contract differently per layout)."""
    jnp = jax.numpy
    rng = np.random.default_rng(11)
    n, dim = 5, group.dim
    y0s = group.exp(0.4 * rng.normal(size=(n, dim)))
    gains = rng.normal(size=(n, dim))
    action = lf.RightAction(group)

    def gen(t, y, gain):  # state-dependent through the first `dim` stored numbers
        return gain * jnp.cos(t) + 0.3 * jnp.sin(y.reshape(-1)[:dim])

    kw = dict(n_steps=6, method="rkmk4", action=action)
    every = solve_ensemble(gen, y0s, (0.0, 0.6), backend="jax", args=gains, **kw)
    final = solve_ensemble(gen, y0s, (0.0, 0.6), backend="jax", args=gains, save="final",
                           block=2, **kw)  # blocks of two, the last padded
    for k in range(n):
        one = lf.solve(gen, y0s[k], (0.0, 0.6), h=0.1, backend="jax", args=gains[k],
                       method="rkmk4", action=action)
        np.testing.assert_allclose(np.asarray(every.y[:, k]), np.asarray(one.y), rtol=0,
                                   atol=1e-13)
        np.testing.assert_allclose(np.asarray(final.y[-1, k]), np.asarray(one.y[-1]), rtol=0,
                                   atol=1e-13)


def test_jax_ensemble_of_vectors(jax):
    m0 = np.array([[np.cos(1.1), 0.0, np.sin(1.1)], [0.0, 0.6, 0.8]])
    kw = dict(n_steps=30, method="cf4", action=lf.LeftAction(lf.SO3))
    ref = solve_ensemble(sphere_batched, m0, (0.0, 2.0), **kw)
    ens = solve_ensemble(sphere_batched, m0, (0.0, 2.0), backend="jax", **kw)
    np.testing.assert_allclose(np.asarray(ens.y), ref.y, atol=1e-12)


def test_jax_ensemble_failure(jax):
    jnp = jax.numpy

    def gen(t, y, k):  # trajectory 2 goes NaN from t = 0.35 on
        bad = (k == 2) & (t >= 0.35)
        return jnp.where(bad, jnp.nan, 1.0) * jnp.array([0.0, 0.0, 1.0])

    R0s = random_rotations(4)
    kw = dict(h=0.1, method="lie_euler", action=ACTION, args=np.arange(4))
    ens = solve_ensemble(gen, R0s, (0, 1), backend="jax", **kw)
    assert not ens.success and ens.status == -1 and "first: index 2" in ens.message
    assert "in the step from t = 0.4" in ens.message  # trajectory 2's last finite state: t = 0.4
    y = np.asarray(ens.y)
    assert len(ens.t) == 11 and np.isnan(y[5:, 2]).all() and np.isfinite(y[:5]).all()
    assert np.isfinite(y[:, [0, 1, 3]]).all() and [f.indices.tolist() for f in ens.failures] == [[2]]
    # the NumPy path gives the same (trajectories are independent on both)
    def batched(t, y, k):
        return np.where(((k == 2) & (t >= 0.35))[:, None], np.nan, 1.0) * np.array([0.0, 0.0, 1.0])

    ref = solve_ensemble(batched, R0s, (0, 1), **kw)
    np.testing.assert_allclose(y, ref.y, atol=1e-13)
    final = solve_ensemble(gen, R0s, (0, 1), backend="jax", save="final", **kw)
    assert not final.success and "1 of 4 trajectories" in final.message
    assert "before t = 1.0 (save='all' locates the step)" in final.message


def test_jax_ensemble_needs_a_traceable_generator(jax):
    with pytest.raises(TypeError, match="jax.numpy"):
        solve_ensemble(lambda t, y: np.array([np.sin(y[2, 1]), 0.0, 1.0]), random_rotations(2),
                       (0, 1), h=0.1, action=ACTION, backend="jax")


@pytest.mark.slow
def test_jax_ensemble_split_over_two_cpu_devices():
    pytest.importorskip("jax")
    code = (
        "import numpy as np, jax, lieflow as lf\n"
        "from lieflow import jax_runtime; jax_runtime.setup()\n"
        "from lieflow.ensemble import solve_ensemble\n"
        "from test_ensemble import ex23_batched\n"
        "assert len(jax.devices()) == 2\n"
        "def gen(t, y, p):\n"
        "    return p['gain'] * ex23_batched(t, y) + p['offset']\n"
        "R0s = lf.SO3.exp(np.random.default_rng(0).normal(size=(5, 3)))\n"
        "p = {'gain': np.linspace(0.5, 1.5, 5), 'offset': np.array([0.1, 0.0, -0.2])}\n"
        "kw = dict(n_steps=10, action=lf.LeftAction(lf.SO3), args=p, args_axis={'gain': 0, 'offset': None})\n"
        "ens = solve_ensemble(gen, R0s, (0, 1), backend='jax', **kw)\n"
        "one = solve_ensemble(gen, R0s, (0, 1), backend='jax', devices=jax.devices()[:1], **kw)\n"
        "ref = solve_ensemble(lambda t, y, q: q['gain'][:, None] * ex23_batched(t, y) + q['offset'],"
        " R0s, (0, 1), **kw)\n"
        "assert ens.y.shape == (11, 5, 3, 3), ens.y.shape\n"
        "np.testing.assert_allclose(np.asarray(ens.y), ref.y, atol=1e-12)\n"
        "np.testing.assert_allclose(np.asarray(one.y), ref.y, atol=1e-12)\n"
        "for block in (64, 2):  # blocks per device: one; two of two, the last padded\n"
        "    fin = solve_ensemble(gen, R0s, (0, 1), backend='jax', save='final', block=block, **kw)\n"
        "    np.testing.assert_allclose(np.asarray(fin.y[-1]), ref.y[-1], atol=1e-12)\n")
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2",
               JAX_PLATFORMS="cpu",
               PYTHONPATH=os.pathsep.join([os.path.dirname(__file__), os.environ.get("PYTHONPATH", "")]))
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]


# --- every core by default ------------------------------------------------------------------


def in_fresh_python(code, **env):
    """Run ``code`` in a new Python (this test folder importable); its stdout."""
    env = dict(os.environ, JAX_PLATFORMS="cpu", **env,
               PYTHONPATH=os.pathsep.join([os.path.dirname(__file__), os.environ.get("PYTHONPATH", "")]))
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    return out


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs two cores")
def test_default_uses_every_core_and_equals_one_core():
    # in a fresh Python: one that imported JAX (as this test session may have) does not fork
    code = (
        "import os, sys, numpy as np\n"
        "from lieflow.ensemble import solve_ensemble\n"
        "from test_ensemble import scaled, random_rotations, ACTION\n"
        "gains, R0s = np.linspace(0.5, 1.5, 600), random_rotations(600, seed=8)\n"
        "kw = dict(n_steps=400, action=ACTION, args=gains, method='rkmk4')\n"
        "one = solve_ensemble(scaled, R0s, (0.0, 1.0), workers=1, **kw)\n"
        "every = solve_ensemble(scaled, R0s, (0.0, 1.0), **kw)\n"
        "assert one.workers == 1 and one.chunks == 1\n"
        "assert every.workers == every.chunks == min(len(os.sched_getaffinity(0)), 600 // 256,\n"
        "                                            600 * 400 // 100_000) >= 2\n"
        "np.testing.assert_array_equal(every.y, one.y)  # bit for bit\n"
        "# a batch too small, or a run too short, to be worth a process stays in one\n"
        "assert solve_ensemble(scaled, R0s[:100], (0, 1), n_steps=8, action=ACTION,"
        " args=gains[:100]).workers == 1\n"
        "assert solve_ensemble(scaled, R0s, (0, 1), n_steps=8, action=ACTION,"
        " args=gains).workers == 1\n"
        "import jax  # now forking is unsafe: one process, the same numbers\n"
        "again = solve_ensemble(scaled, R0s, (0.0, 1.0), **kw)\n"
        "assert again.workers == 1\n"
        "np.testing.assert_array_equal(again.y, one.y)\n")
    in_fresh_python(code)


JAX_DEVICES_CODE = (
    "import os, numpy as np, lieflow as lf, warnings\n"
    "from lieflow import jax_runtime; jax = jax_runtime.setup()\n"
    "from test_ensemble import ex23_batched\n"
    "R0s = lf.SO3.exp(np.random.default_rng(0).normal(size=(6, 3)))\n"
    "kw = dict(n_steps=5, action=lf.LeftAction(lf.SO3), backend='jax', save='final')\n"
    "e = lf.solve_ensemble(ex23_batched, R0s, (0, 1), **kw)\n"
    "one = lf.solve_ensemble(ex23_batched, R0s, (0, 1), workers=1, **kw)\n"
    "np.testing.assert_allclose(np.asarray(e.y), np.asarray(one.y), rtol=0, atol=1e-13)\n"
    "print(len(jax.devices()), e.workers, one.workers, repr(jax_runtime.cpu_devices_note()))\n")


def test_the_compiled_loop_option_changes_no_number(tmp_path):
    """lieflow adds one XLA option at its first load of JAX (jax_runtime.LOOP_FLAG): off by
    LIEFLOW_XLA_LOOPS=0, left out where XLA_FLAGS passes backend options of the user's, and
    the states are the same bit for bit either way."""
    code = ("import os, numpy as np\n"
            "from lieflow import jax_runtime as rt\n"
            "jax = rt.setup()\n"
            "import lieflow as lf\n"
            "from lieflow.examples import example23 as ex\n"
            "s = lf.solve(ex.generator, ex.Y0, (0.0, 1.0), h=0.01, action=ex.ACTION, backend='jax')\n"
            "np.save(os.environ['OUT'], np.asarray(s.y))\n"
            "print(os.environ.get('XLA_FLAGS', ''))\n")
    runs = {"default": {}, "off": {"LIEFLOW_XLA_LOOPS": "0"},
            "own": {"XLA_FLAGS": "--xla_backend_extra_options=xla_cpu_use_thunk_runtime=true"}}
    flags, states = {}, {}
    for name, env in runs.items():
        out = str(tmp_path / f"{name}.npy")
        flags[name] = in_fresh_python(code, **{"XLA_FLAGS": "", **env, "OUT": out}).stdout.strip()
        states[name] = np.load(out)
    from lieflow import jax_runtime
    assert jax_runtime.LOOP_FLAG in flags["default"]
    assert jax_runtime.LOOP_FLAG not in flags["off"]
    assert flags["own"] == runs["own"]["XLA_FLAGS"]
    np.testing.assert_array_equal(states["default"], states["off"])


def test_jax_asks_for_a_cpu_device_per_core():
    pytest.importorskip("jax")
    cores = len(os.sched_getaffinity(0))
    out = in_fresh_python(JAX_DEVICES_CODE, XLA_FLAGS="")
    assert out.stdout.split() == [str(cores), str(min(cores, 6)), "1", "''"]


@pytest.mark.slow
def test_jax_cpu_devices_opt_out_and_too_late():
    pytest.importorskip("jax")
    out = in_fresh_python(JAX_DEVICES_CODE, XLA_FLAGS="", LIEFLOW_CPU_DEVICES="1")
    assert out.stdout.split() == ["1", "1", "1", "''"]
    # JAX started before lieflow could ask: one device, said, no crash
    late = "import jax, jax.numpy as jnp; jnp.ones(1).block_until_ready()\n" + JAX_DEVICES_CODE
    out = in_fresh_python(late, XLA_FLAGS="")
    if len(os.sched_getaffinity(0)) > 1:
        assert out.stdout.startswith("1 1 1 ") and "JAX started before lieflow" in out.stdout
        assert "RuntimeWarning" in out.stderr


def test_jax_ensemble_in_chunks(jax):
    gains = np.linspace(0.5, 1.5, 7)
    R0s = random_rotations(7, seed=9)
    kw = dict(n_steps=6, action=ACTION, args=gains, backend="jax")
    whole = solve_ensemble(scaled, R0s, (0.0, 1.0), **kw)
    for save in ("all", "final"):
        split = solve_ensemble(scaled, R0s, (0.0, 1.0), chunk_size=3, save=save, **kw)
        assert split.chunks == 3 and split.success and split.y.shape[1] == 7  # the last padded, cut
        # XLA may vectorise a batch of 3 unlike one of 7: round-off of 6 steps, entries <= 1
        np.testing.assert_allclose(np.asarray(split.y[-1]), np.asarray(whole.y[-1]), rtol=0,
                                   atol=1e-14)


def test_reductions_leave_out_the_lost_trajectories_only():
    import lieflow as lf

    def gen(t, y, k):
        xi = np.tile([0.3, 0.0, 1.0], (y.shape[0], 1))
        xi[(k == 5) & (t > 0.5)] = np.nan
        return xi

    R0s = random_rotations(12)
    kw = dict(h=0.1, method="rkmk4", action=ACTION, args=np.arange(12), save="final", workers=1)
    whole = solve_ensemble(gen, R0s, (0, 1), **kw)
    finite = np.delete(whole.y[-1].reshape(12, -1), 5, axis=0)
    for size in (None, 4, 5):
        m = solve_ensemble(gen, R0s, (0, 1), chunk_size=size, reduce=lf.reducers.Moments(), **kw)
        assert m.reduced["count"] == 11 and [f.indices.tolist() for f in m.failures] == [[5]]
        # the mean of the 11 that reached t1 (pairwise merges: to rounding)
        np.testing.assert_allclose(m.reduced["mean"], finite.mean(axis=0), rtol=0, atol=1e-15)
        e = solve_ensemble(gen, R0s, (0, 1), chunk_size=size, reduce=lf.reducers.Extrema(), **kw)
        assert np.isfinite(e.reduced["max"]).all() and 5 not in e.reduced["argmax"]
    with pytest.raises(ValueError, match="save='all'"):
        solve_ensemble(gen, R0s, (0, 1), **{**kw, "save": "final"},
                       reduce=lf.reducers.CrossingTimes(lambda t, y: y[..., 0, 0]))
