"""The mistakes a newcomer makes, each with the message (what is wrong, what to do) or the
behaviour now expected. One test per row of the issue's table."""

import os
import subprocess
import sys

import numpy as np
import pytest

import lieflow as lf
from float32_process import run_float32
from lieflow.examples import example23

SO3 = lf.SO3
ACTION = lf.LeftAction(SO3)


def spin(t, y):
    return np.array([0.0, 0.0, 1.0])


def test_a_group_where_an_action_belongs():
    with pytest.raises(TypeError) as info:
        lf.solve(spin, np.eye(3), (0, 1), h=0.1, action=SO3)
    text = str(info.value)
    assert "not the group SO(3)" in text
    assert "lf.RightAction(lf.SO3)" in text and "body frame" in text
    assert "lf.LeftAction(lf.SO3)" in text and "spatial" in text
    with pytest.raises(TypeError, match="RightAction"):
        lf.solve_ensemble(spin, np.eye(3)[None], (0, 1), h=0.1, action=SO3)


def test_rtol_zero_says_what_is_wrong():
    with pytest.raises(ValueError) as info:
        lf.solve(spin, np.eye(3), (0, 1), method="rkmk45", rtol=0, action=ACTION)
    assert str(info.value) == "rtol must be positive; got rtol = 0.0"  # no word of t_span
    with pytest.raises(ValueError, match=r"its sign follows t_span"):  # where it does apply
        lf.solve(spin, np.eye(3), (0, 1), h=-0.1, action=ACTION)


def test_one_rotation_instead_of_a_batch():
    with pytest.raises(ValueError) as info:
        lf.solve_ensemble(spin, np.eye(3), (0, 1), h=0.1, action=ACTION)
    text = str(info.value)
    assert "one SO(3) element, not a batch" in text and "y0s[None]" in text
    assert "points='vectors'" in text
    ens = lf.solve_ensemble(lambda t, v: np.tile([0.0, 0.0, 1.0], (3, 1)), np.eye(3), (0, 1),
                            h=0.1, action=ACTION, points="vectors")  # three vectors of S^2
    assert ens.success and ens.y.shape == (11, 3, 3)
    one = lf.solve_ensemble(spin, np.eye(3)[None], (0, 1), h=0.1, action=ACTION)
    assert one.success and one.y.shape == (11, 1, 3, 3)


@pytest.mark.parametrize("generator, error, words", [
    (lambda t, y: np.zeros(4), ValueError, "returned shape (4,) at t = 0.0; SO(3) needs"),
    (lambda y, t: y[0] * np.ones(3), TypeError, "generator raised IndexError"),  # (y, t)
])
def test_a_wrong_generator_raises_at_its_first_call(generator, error, words):
    with pytest.raises(error) as info:
        lf.solve(generator, np.eye(3), (0, 1), h=0.1, action=ACTION)
    text = str(info.value)
    assert words in text
    assert "lieflow calls generator(t, y) with the time first" in text
    assert "point of shape (3, 3)" in text


def test_a_generator_failing_later_ends_the_solve_with_its_steps():
    def late(t, y):  # fine at first, wrong from t = 0.5 on: a numerical failure, not a mistake
        if t > 0.5:
            raise ZeroDivisionError("boom")
        return spin(t, y)

    sol = lf.solve(late, np.eye(3), (0, 1), h=0.1, action=ACTION)
    assert not sol.success and sol.outcome is lf.Outcome.GENERATOR_RAISED
    assert "t = 0.55" in sol.message and len(sol.t) == 6


def test_nan_in_y0_with_check_false():
    with pytest.raises(ValueError, match="y0 contains NaN or inf"):
        lf.solve(spin, np.full((3, 3), np.nan), (0, 1), h=0.1, action=ACTION, check=False)


def test_h_and_rtol_together():
    with pytest.raises(ValueError) as info:
        lf.solve(spin, np.eye(3), (0, 1), h=0.1, rtol=1e-8, atol=1e-9, action=ACTION)
    assert "h = 0.1 asks for fixed steps, which do not use rtol, atol" in str(info.value)


def test_rotations_off_the_group_and_in_float32():
    R = SO3.exp(np.array([0.3, -0.2, 0.5]))
    assert lf.solve(spin, R.astype(np.float32), (0, 1), h=0.1, action=ACTION).success
    rounded = np.round(R, 6)
    with pytest.raises(ValueError) as info:
        lf.solve(spin, rounded, (0, 1), h=0.1, action=ACTION)
    assert "lf.SO3.project(g) gives the nearest element" in str(info.value)
    near = SO3.project(rounded)
    assert lf.solve(spin, near, (0, 1), h=0.1, action=ACTION).success
    assert np.abs(near - R).max() < 1e-6  # the projection moves it by the rounding only


def test_a_single_point_generator_in_a_numpy_ensemble():
    with pytest.raises(ValueError) as info:
        lf.solve_ensemble(spin, np.stack([np.eye(3)] * 4), (0, 1), h=0.1, action=ACTION)
    text = str(info.value)
    assert "needs (4, 3)" in text and "the whole batch" in text and "y[..., 0, 1]" in text


def test_one_word_for_body_and_spatial_rates():
    def accel(t, g, w):
        return -0.1 * w

    kw = dict(h=0.1, group=SO3, method="rkmk4")
    body = lf.solve_second_order(accel, np.eye(3), np.ones(3), (0, 1), rates="body", **kw)
    old = lf.solve_second_order(accel, np.eye(3), np.ones(3), (0, 1), side="left", **kw)
    np.testing.assert_array_equal(body.g, old.g)
    # body rates in solve_second_order are lf.solve's RightAction kinematics
    first = lf.solve(lambda t, R: np.exp(-0.1 * t) * np.ones(3), np.eye(3), (0, 1), h=0.1,
                     method="rkmk4", action=lf.RightAction(SO3))
    np.testing.assert_allclose(body.g[-1], first.y[-1], rtol=0, atol=1e-6)  # rk error
    with pytest.raises(ValueError, match="contradict"):
        lf.solve_second_order(accel, np.eye(3), np.ones(3), (0, 1), rates="body", side="right",
                              **kw)


def test_public_array_namespace():
    assert lf.array_namespace(np.ones(3)) is np
    assert example23.generator(0.0, np.eye(3)).shape == (3,)


# --- JAX's configuration is the user's ---------------------------------------------------


def run_python(code):
    env = {k: v for k, v in os.environ.items() if k != "JAX_ENABLE_X64"}
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300, env=env)


def test_lieflow_leaves_jax_x64_alone():
    pytest.importorskip("jax")
    code = (
        "import numpy as np, jax, jax.numpy as jnp, lieflow as lf\n"
        "from lieflow.examples import example23 as ex\n"
        "y0 = jnp.asarray(ex.Y0)  # made before lieflow's first call: float32\n"
        "sol = lf.solve(ex.generator, y0, (0, 1), h=0.1, action=ex.ACTION)\n"
        "assert not jax.config.jax_enable_x64, 'lieflow turned x64 on'\n"
        "assert sol.y.dtype == jnp.float32, sol.y.dtype\n"
        "assert 'in float32' in sol.message and 'jax_enable_x64' in sol.message, sol.message\n"
        "g = jax.grad(lambda a: lf.integrate(lambda t, y, a: a * jnp.ones(3), y0, 0.0, 1.0, 10,\n"
        "    action=ex.ACTION, args=a)[0, 0])(1.0)\n"
        "assert g.dtype == jnp.float32\n"
        "jax.config.update('jax_enable_x64', True)\n"
        "sol = lf.solve(ex.generator, ex.Y0, (0, 1), h=0.1, action=ex.ACTION, backend='jax')\n"
        "assert sol.y.dtype == jnp.float64 and 'float32' not in sol.message\n")
    out = run_python(code)
    assert out.returncode == 0, out.stderr[-2000:]


# --- the command line ------------------------------------------------------------------------


def test_cli_version():
    out = subprocess.run([sys.executable, "-m", "lieflow", "--version"], capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == f"lieflow {lf.__version__}"


def test_cli_closed_pipe_ends_quietly():
    # `lieflow methods | head -1`: the reader is gone before lieflow writes
    read, write = os.pipe()
    os.close(read)
    try:
        out = subprocess.run([sys.executable, "-m", "lieflow", "methods"], stdout=write,
                             stderr=subprocess.PIPE, text=True, timeout=120)
    finally:
        os.close(write)
    assert out.returncode == 0 and out.stderr == ""


#: A Python start-up hook that makes matplotlib and JAX unimportable: the core install
#: (``pip install .``, no extras) as far as the command line can tell.
NO_EXTRAS = '''
import sys
class _NoExtras:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("matplotlib", "jax", "jaxlib"):
            raise ModuleNotFoundError(f"No module named {name!r}")
        return None
sys.meta_path.insert(0, _NoExtras())
'''


@pytest.mark.slow
@pytest.mark.parametrize("argv, status", [
    (["--version"], 0), (["methods"], 0), (["figure1", "--quick"], 2),
    (["convergence", "pendulum"], 2), (["simulate", "pendulum", "--t1", "1"], 0),
    (["simulate", "pendulum", "--t1", "1", "--plot", "p.png"], 2),
    (["simulate", "spacecraft", "--t1", "1"], 0), (["simulate", "multirotor", "--t1", "1"], 0),
])
def test_every_subcommand_without_the_extras(argv, status, tmp_path):
    (tmp_path / "sitecustomize.py").write_text(NO_EXTRAS)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tmp_path),
                                                       os.environ.get("PYTHONPATH", "")]))
    out = subprocess.run([sys.executable, "-m", "lieflow", *argv], capture_output=True,
                         text=True, timeout=300, env=env, cwd=tmp_path)
    assert out.returncode == status, out.stderr[-2000:]
    assert "Traceback" not in out.stderr
    if status == 2:  # one line that names the extra, and nothing computed or written
        assert out.stderr.count("\n") == 1 and 'pip install "lieflow[plot]"' in out.stderr
        assert out.stdout == "" and not any(tmp_path.glob("*.png"))


# -- a third review as a newcomer (core solve, ensembles, S3) ---------------------------------

def test_event_attributes_are_checked_as_scipy_checks_them():
    for attribute, value, match in (("terminal", -1, "terminal must be a bool or a positive int"),
                                    ("terminal", 1.5, "terminal must be"),
                                    ("direction", "up", "direction must be a number")):
        def event(t, y):
            return y[0, 0] - 0.5

        setattr(event, attribute, value)
        with pytest.raises(ValueError, match=match):
            lf.solve(example23.generator, example23.Y0, (0, 1), h=0.1, action=ACTION, events=event)


def test_to_scipy_takes_float32_points_at_float32_round_off_and_check_false():
    q = lf.S3.exp(np.array([0.3, 0.2, 0.1])) * (1 + 6e-8)  # float32's round-off, about
    np.testing.assert_allclose(lf.S3.to_scipy(q.astype(np.float32)).as_quat(), q, atol=1e-7)
    with pytest.raises(ValueError, match="not an element of S3"):
        lf.S3.to_scipy(q)  # float64: 1e-10
    np.testing.assert_allclose(lf.S3.to_scipy(q, check=False).as_quat(), q / np.linalg.norm(q),
                               atol=1e-15)
    R = lf.SO3.exp(np.array([0.3, 0.2, 0.1]))
    assert lf.SO3.to_scipy(R.astype(np.float32)).as_matrix().shape == (3, 3)
    assert lf.SO3.to_scipy(R + 1e-7, check=False).as_matrix().shape == (3, 3)


def test_a_step_too_small_for_a_grid_is_named_before_any_memory_is_taken():
    with pytest.raises(ValueError, match=r"h = 1e-300 needs 1e\+300 steps.*give a larger h"):
        lf.solve(spin, np.eye(3), (0, 1), h=1e-300, action=ACTION)


def test_args_are_passed_as_one_object_and_the_mistake_says_so():
    def generator(t, y, a, b):
        return spin(t, y)

    with pytest.raises(TypeError, match=r"generator\(t, y, args\) with args passed on as one object"):
        lf.solve(generator, np.eye(3), (0, 1), h=0.1, action=ACTION, args=(1.0, 2.0))


def test_sampling_seeds_are_integers():
    with pytest.raises(ValueError, match="must be integers"):
        lf.sampling.normal(1.5, 0, 3)
    np.testing.assert_array_equal(lf.sampling.normal(np.int64(3), 0, 2), lf.sampling.normal(3, 0, 2))


def test_every_method_row_has_every_column():
    rows = lf.methods()
    keys = set(rows[0])
    assert all(set(r) == keys for r in rows) and "dexpinv" in keys
    assert {r["name"]: r["dexpinv"] for r in rows}["rkmk4_opt"] is None


def test_a_custom_tableau_with_embedded_weights_says_it_runs_fixed_steps():
    from lieflow.methods.tableau import tableau_from_text
    bs = tableau_from_text([[], ["1/2"], ["0", "3/4"], ["2/9", "1/3", "4/9"]], ["2/9", "1/3", "4/9", "0"],
                           ["0", "1/2", "3/4", "1"], 3, "bs23",
                           b_hat=["7/24", "1/4", "1/3", "1/8"], order_hat=2)
    with pytest.raises(ValueError, match="custom tableau runs fixed steps only"):
        lf.solve(spin, np.eye(3), (0, 1), method=lf.RKMK(bs), action=ACTION)


def test_a_nan_initial_value_in_an_ensemble_is_named_by_its_row():
    y0s = np.stack([np.eye(3)] * 4)
    y0s[2, 0, 0] = np.nan
    with pytest.raises(ValueError, match=r"1 of its 4 rows \(the first: index 2\)"):
        lf.solve_ensemble(lambda t, y: np.zeros(y.shape[:-2] + (3,)), y0s, (0, 1), h=0.1,
                          action=ACTION)


# --- the groups used directly (a review of the groups API as a new user would use it) ----

def test_every_public_map_names_the_shapes_it_takes():
    cases = [(lambda: SO3.dexp(np.zeros(4), np.zeros(4)), r"argument 1 of SO\(3\)\.dexp .*\(\.\.\., 3\); got shape \(4,\)"),
             (lambda: SO3.dexpinv(np.zeros(3), np.zeros(2), "right"), r"argument 2 of SO\(3\)\.dexpinv"),
             (lambda: lf.SE3.Ad(np.eye(4), np.zeros(7)), r"argument 2 of SE\(3\)\.Ad .*\(\.\.\., 6\)"),
             (lambda: lf.SE3.inverse(np.eye(3)), r"SE\(3\)\.inverse takes elements of shape \(\.\.\., 4, 4\)"),
             (lambda: SO3.project(np.eye(4)), r"SO\(3\)\.project takes elements"),
             (lambda: lf.S3.project(np.ones(3)), r"S3\.project takes elements of shape \(\.\.\., 4\)"),
             (lambda: lf.SO2.bracket(np.zeros(1), np.zeros(3)), r"argument 2 of SO\(2\)\.bracket"),
             (lambda: lf.SE23.dexp(np.zeros(6), np.zeros(9)), r"argument 1 of SE_2\(3\)\.dexp"),
             (lambda: SO3.dexp(np.zeros(3), np.zeros(3), order=-1), "order must be None"),
             (lambda: SO3.dexpinv(np.zeros(3), np.zeros(3), order="2"), "order must be None")]
    for call, message in cases:
        with pytest.raises(ValueError, match=message):
            call()
    # right shapes, batches and lists still work
    assert SO3.dexp(np.zeros((2, 3)), [1.0, 2.0, 3.0], "right", 2).shape == (2, 3)


def test_group_inputs_that_are_refused_not_quietly_changed():
    with pytest.raises(TypeError, match="complex"):
        SO3.exp(np.full(3, 0.1 + 1j))
    with pytest.raises(ValueError, match="tol must be a finite number"):
        SO3.check(5 * np.eye(3), tol=np.nan)
    SO3.check(np.zeros((0, 3, 3)))  # an empty batch has nothing off the group
    assert SO3.is_member(np.zeros((0, 3, 3)))
    batch = np.stack([np.eye(3)] * 3 + [2 * np.eye(3)])
    with pytest.raises(ValueError, match=r"at index 3 of the batch; lf\.SO3\.project\(g\)"):
        SO3.check(batch)
    with pytest.raises(ValueError, match=r"lf\.SL\(2\)\.project\(g\)"):
        lf.SL(2).check(2 * np.eye(2))


def test_loop_options_are_positive_ints():
    for options in (dict(buffer=0), dict(buffer=2.5), dict(unroll=0), dict(unroll=-2)):
        name = next(iter(options))
        with pytest.raises(ValueError, match=f"{name} must be a positive int"):
            lf.solve(spin, np.eye(3), (0, 1), method="rkmk45", action=ACTION, **options)


def test_an_unreachable_scheduler_is_named(monkeypatch):
    pytest.importorskip("dask.distributed")
    from lieflow import distributed

    monkeypatch.setattr(distributed, "CONNECT_TIMEOUT", 2)
    with pytest.raises(ValueError, match="cannot reach a Dask scheduler at 'tcp://127.0.0.1:9'"):
        distributed.connect("tcp://127.0.0.1:9")


def test_float32_warns_of_an_rtol_it_cannot_resolve():
    # in a process of its own: JAX's x64 off, so the compiled path computes in float32
    pytest.importorskip("jax")
    code = (
        "import warnings, jax.numpy as jnp, lieflow as lf\n"
        "from lieflow.examples import example23 as ex\n"
        "y0 = jnp.asarray(ex.Y0)\n"
        "with warnings.catch_warnings(record=True) as caught:\n"
        "    warnings.simplefilter('always')\n"
        "    lf.solve(ex.generator, y0, (0.0, 0.1), action=ex.ACTION, method='rkmk45', rtol=1e-10,"
        " atol=1e-10)\n"
        "    lf.solve(ex.generator, y0, (0.0, 0.1), action=ex.ACTION, method='rkmk45')\n"
        "print('|'.join(str(w.message) for w in caught))\n")
    messages = run_float32(code).strip().split("|")
    # one warning, of the tight rtol; the default rtol (1e-6) is not warned of
    assert len(messages) == 1 and "rtol = 1e-10 is below what float32 resolves" in messages[0]
