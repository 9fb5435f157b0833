"""lieflow.solve_ensemble on Dask (client=), reductions, reproducible sampling, failures,
resume; a LocalCluster of two worker processes on the loopback interface."""

import os
import signal
import sys
import threading
import time

import numpy as np
import pytest

import lieflow as lf
from lieflow import reducers, sampling

from test_ensemble import ACTION, ex23_batched, random_rotations

distributed = pytest.importorskip("dask.distributed")
cloudpickle = pytest.importorskip("cloudpickle")
# the workers cannot import this test module: its functions travel by value
cloudpickle.register_pickle_by_value(sys.modules[__name__])
cloudpickle.register_pickle_by_value(sys.modules["test_ensemble"])

N, STEPS = 150, 12


def gained(t, y, gain):
    """Example 23 times a per-trajectory gain: NumPy batches or one JAX trajectory."""
    xp = lf.array_namespace(y, gain)
    return xp.asarray(gain)[..., None] * ex23_batched(t, y)


@pytest.fixture(scope="module")
def client():
    cluster = distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1,
                                       host="127.0.0.1", dashboard_address=None)
    with distributed.Client(cluster, timeout=60) as c:
        yield c
    cluster.close()


@pytest.fixture(scope="module")
def problem():
    return dict(generator=gained, y0s=random_rotations(N, seed=4), t_span=(0.0, 1.0),
                n_steps=STEPS, action=ACTION, args=np.linspace(0.5, 1.5, N))


@pytest.fixture(scope="module")
def reference(problem):
    return lf.solve_ensemble(**problem, workers=1)


def test_dask_equals_the_in_process_run_bit_for_bit(client, problem, reference):
    for size in (1, 37, N):  # chunk size changes no number
        ens = lf.solve_ensemble(**problem, client=client, chunk_size=size)
        assert ens.success and ens.workers == 2 and ens.chunks == -(-N // size)
        np.testing.assert_array_equal(ens.t, reference.t)
        np.testing.assert_array_equal(ens.y, reference.y)
    final = lf.solve_ensemble(**problem, client=client, chunk_size=40, save="final")
    np.testing.assert_array_equal(final.y[-1], reference.y[-1])
    # an address string connects a client of its own (and closes it)
    ens = lf.solve_ensemble(**problem, client=client.scheduler.address, chunk_size=50)
    np.testing.assert_array_equal(ens.y, reference.y)


def test_in_process_chunks_and_workers_change_no_number(problem, reference):
    for workers, size in ((1, 7), (2, None), (2, 64), (3, 149)):
        ens = lf.solve_ensemble(**problem, workers=workers, chunk_size=size)
        np.testing.assert_array_equal(ens.y, reference.y)
    # every method: a chunk of one trajectory equals its row of the whole batch
    for method in ("rkmk6", "cf4", "cg3", "rkmk45", "rk4"):
        whole = lf.solve_ensemble(**problem, method=method, workers=1, save="final")
        split = lf.solve_ensemble(**problem, method=method, chunk_size=11, workers=1, save="final")
        np.testing.assert_array_equal(split.y, whole.y)


def test_reductions_equal_reducing_the_gathered_states(client, problem, reference):
    final = reference.y[-1].reshape(N, -1)
    crossing = reducers.CrossingTimes(lambda t, y: y[..., 0, 0] - 0.2)
    hist = reducers.Histogram(lambda t, y: y[-1, :, 0, 0], np.linspace(-1, 1, 9))
    extrema = reducers.Extrema(lambda t, y: y[-1, :, 2, 2])
    kinds = {"moments": reducers.Moments(), "hist": hist, "extrema": extrema,
             "crossing": crossing}
    for name, reducer in kinds.items():
        local = lf.solve_ensemble(**problem, chunk_size=23, reduce=reducer, workers=1)
        dask = lf.solve_ensemble(**problem, chunk_size=23, reduce=reducer, client=client)
        assert local.y is None and dask.y is None and local.chunks == 7
        # the same chunks folded in the same order: the same numbers anywhere
        for key in (local.reduced if isinstance(local.reduced, dict) else {"v": 0}):
            a = local.reduced[key] if key != "v" else local.reduced
            b = dask.reduced[key] if key != "v" else dask.reduced
            np.testing.assert_array_equal(a, b)
        r = local.reduced
        if name == "moments":
            assert r["count"] == N
            # Chan's merge rounds differently from one pass: a few ulps of entries <= 1
            np.testing.assert_allclose(r["mean"], final.mean(axis=0), rtol=0, atol=1e-15)
            np.testing.assert_allclose(r["cov"], np.cov(final.T), rtol=0, atol=1e-15)
        elif name == "hist":
            x = reference.y[-1, :, 0, 0]
            np.testing.assert_array_equal(r["counts"], np.histogram(x, hist.edges)[0])
            assert r["below"] + r["above"] + r["counts"].sum() == N and r["nan"] == 0
        elif name == "extrema":
            x = reference.y[-1, :, 2, 2]
            assert r["min"] == x.min() and r["argmin"] == np.argmin(x)
            assert r["max"] == x.max() and r["argmax"] == np.argmax(x)
        else:
            np.testing.assert_array_equal(r, crossing.finish(crossing.chunk(reference, 0)))
            g = reference.y[..., 0, 0] - 0.2
            k = np.argmax((g[:-1] < 0) != (g[1:] < 0), axis=0)
            crossed = ((g[:-1] < 0) != (g[1:] < 0)).any(axis=0)
            assert np.isnan(r[~crossed]).all() and crossed.sum() > 10
            # the interpolated time lies in the step where the sign changed
            idx = np.flatnonzero(crossed)
            assert np.all(reference.t[k[idx]] <= r[idx]) and np.all(r[idx] <= reference.t[k[idx] + 1])
    # save="final" and reduce compose: the moments of the final states, none stored
    fin = lf.solve_ensemble(**problem, save="final", reduce=reducers.Moments(), client=client,
                            chunk_size=23)
    np.testing.assert_array_equal(fin.reduced["mean"], lf.solve_ensemble(
        **problem, chunk_size=23, reduce=reducers.Moments(), workers=1).reduced["mean"])


def test_sampled_parameters_do_not_depend_on_the_chunking():
    whole = sampling.normal(11, 0, 1000, size=(2, 3), stream=1)
    for size in (1, 7, 333, 999):
        parts = [sampling.normal(11, a, min(a + size, 1000), size=(2, 3), stream=1)
                 for a in range(0, 1000, size)]
        np.testing.assert_array_equal(np.concatenate(parts), whole)
    # one trajectory alone, the last one
    np.testing.assert_array_equal(sampling.normal(11, 999, 1000, size=(2, 3), stream=1), whole[-1:])
    # another stream or seed: other numbers; the moments of N(0, 1) within 5 sigma
    assert not np.any(sampling.normal(11, 0, 1000, (2, 3), stream=2) == whole)
    assert not np.any(sampling.normal(12, 0, 1000, (2, 3), stream=1) == whole)
    x = sampling.normal(3, 0, 10**5).ravel()
    assert abs(x.mean()) < 5 / np.sqrt(x.size) and abs(x.var() - 1) < 5 * np.sqrt(2 / x.size)
    u = sampling.uniform(3, 0, 10**5)
    assert 0 < u.min() and u.max() < 1 and abs(u.mean() - 0.5) < 5 * np.sqrt(1 / 12 / u.size)
    with pytest.raises(ValueError, match="seed"):
        sampling.uniform(-1, 0, 3)


def raising_gain(t, y, gain):
    """Raises for the trajectories whose gain is in [1.0, 1.02) once t > 0.3."""
    if t > 0.3 and np.any((gain >= 1.0) & (gain < 1.02)):
        raise RuntimeError("rotor model out of range")
    return gained(t, y, gain)


def test_a_raising_chunk_is_reported_and_the_rest_completes(client, problem, reference):
    bad = np.flatnonzero((problem["args"] >= 1.0) & (problem["args"] < 1.02))
    assert bad.size >= 1 and bad.max() - bad.min() < 30  # all in one or two chunks of 30
    for kw in (dict(client=client), dict(workers=1)):
        ens = lf.solve_ensemble(**{**problem, "generator": raising_gain}, chunk_size=30, **kw)
        assert not ens.success and ens.status == -1 and "rotor model out of range" in ens.message
        lost = np.concatenate([f.indices for f in ens.failures])
        chunks = np.unique(bad // 30)
        np.testing.assert_array_equal(lost, np.concatenate([np.arange(30 * c, 30 * c + 30)
                                                            for c in chunks]))
        assert all("t = 0.33" in f.reason for f in ens.failures)  # the first step past 0.3
        ok = np.setdiff1d(np.arange(N), lost)
        np.testing.assert_array_equal(ens.y[:, ok], reference.y[:, ok])
        # the failed chunks: their steps before the one that evaluated t > 0.3, then NaN
        k = int(np.searchsorted(reference.t, 0.3))  # t[k] = 1/3 is that step's end
        np.testing.assert_array_equal(ens.y[:k, lost], reference.y[:k, lost])
        assert np.isnan(ens.y[k:, lost]).all()


def slow_gained(t, y, gain):
    time.sleep(0.01)
    return gained(t, y, gain)


@pytest.mark.slow
def test_a_worker_killed_mid_run_loses_nothing(client, problem, reference):
    pids = client.run(os.getpid)  # {address: pid} of the two workers
    address = min(pids)
    victim = pids[address]
    killed = []

    def kill():  # while the victim solves a chunk, a few into its share of ~2.5 s
        deadline = time.perf_counter() + 60
        while time.perf_counter() < deadline and not killed:
            time.sleep(0.2)
            if len(client.processing().get(address, ())) and time.perf_counter() - start > 1.0:
                os.kill(victim, signal.SIGKILL)
                killed.append(time.perf_counter())

    killer = threading.Thread(target=kill)
    start = time.perf_counter()
    killer.start()
    ens = lf.solve_ensemble(**{**problem, "generator": slow_gained}, client=client, chunk_size=15)
    killer.join()
    assert killed  # it died while solving a chunk
    assert ens.success and ens.chunks == 10
    np.testing.assert_array_equal(ens.y, reference.y)
    client.wait_for_workers(2, timeout=60)  # the nanny restarted it, for the next tests
    assert victim not in client.run(os.getpid).values()


def test_store_resumes_from_the_chunks_finished(tmp_path, problem, reference):
    first = lf.solve_ensemble(**problem, chunk_size=40, store=tmp_path, workers=1)
    np.testing.assert_array_equal(first.y, reference.y)
    files = sorted(tmp_path.glob("chunk_*.npz"))
    assert len(files) == 4
    files[2].unlink()  # as if interrupted before the third chunk was written
    calls = []

    def counting(t, y, gain):
        calls.append(len(y))
        return gained(t, y, gain)

    again = lf.solve_ensemble(**{**problem, "generator": counting}, chunk_size=40, store=tmp_path,
                              workers=1)
    np.testing.assert_array_equal(again.y, reference.y)
    assert set(calls) == {40}  # only the third chunk (trajectories 80 to 119) was solved
    with pytest.raises(ValueError, match="another run"):
        lf.solve_ensemble(**problem, chunk_size=30, store=tmp_path)
    # another action or reducer is another run too
    with pytest.raises(ValueError, match="another run"):
        lf.solve_ensemble(**{**problem, "action": lf.RightAction(problem["action"].group)},
                          chunk_size=40, store=tmp_path, workers=1)


def test_missing_dask_names_the_extra(monkeypatch, problem):
    import builtins
    real = builtins.__import__

    def no_dask(name, *args, **kwargs):
        if name.startswith("dask"):
            raise ImportError("No module named 'dask'")
        return real(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_dask)
    with pytest.raises(ImportError, match=r"lieflow\[dask\]"):
        lf.solve_ensemble(**problem, client="tcp://127.0.0.1:1")


def test_bad_options(problem):
    with pytest.raises(TypeError, match="reduce must have"):
        lf.solve_ensemble(**problem, reduce=len)
    with pytest.raises(ValueError, match="chunk_size"):
        lf.solve_ensemble(**problem, chunk_size=0)
    with pytest.raises(ValueError, match="workers"):
        lf.solve_ensemble(**problem, workers=-2)
    with pytest.raises(TypeError, match="dask.distributed.Client"):
        lf.solve_ensemble(**problem, client=42)
    with pytest.raises(ValueError, match="bins"):
        reducers.Histogram(lambda t, y: y, [1.0, 0.0])


# --- the JAX backend on Dask: compiled once per worker -------------------------------------

class TraceCounter:
    """``gained``, writing one line per call into ``folder/PID`` (JAX calls it only while
    tracing, so the lines count compilations in each process)."""

    def __init__(self, folder):
        self.folder = str(folder)

    def __call__(self, t, y, gain):
        with open(os.path.join(self.folder, str(os.getpid())), "a") as f:
            f.write("x\n")
        return gained(t, y, gain)


@pytest.mark.slow
def test_jax_on_dask_compiles_once_per_worker(client, problem, reference, tmp_path):
    pytest.importorskip("jax")
    from lieflow import jax_runtime

    here, there = tmp_path / "here", tmp_path / "there"
    here.mkdir()
    there.mkdir()
    kw = {**problem, "backend": "jax", "save": "final"}
    jax_runtime.setup()  # float64 here, and so on the workers
    lf.solve_ensemble(**{**kw, "generator": TraceCounter(here)}, chunk_size=N)
    (per_compile,) = [len(p.read_text().split()) for p in here.iterdir()]
    ens = lf.solve_ensemble(**{**kw, "generator": TraceCounter(there)}, client=client, chunk_size=20)
    assert ens.success and ens.chunks == 8 and isinstance(ens.y, np.ndarray)
    counts = [len(p.read_text().split()) for p in there.iterdir()]
    assert counts and all(c == per_compile for c in counts), (counts, per_compile)
    # float64 JAX against float64 NumPy: round-off of 12 steps on entries <= 1
    np.testing.assert_allclose(ens.y[-1], reference.y[-1], rtol=0, atol=1e-13)


# --- the dispersion study ------------------------------------------------------------------

def test_dispersion_command_writes_its_figure_and_tables(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    import json

    from lieflow.cli import main
    from lieflow.examples import dispersion

    assert main(["simulate", "multirotor", "--monte-carlo", "12", "--t1", "0.5", "--h", "0.05",
                 "--workers", "2", "--out", str(tmp_path), "--seed", "3"]) == 0
    assert "12 flights" in capsys.readouterr().out
    for name in ("dispersion.png", "dispersion_summary.csv", "dispersion.json"):
        assert (tmp_path / name).stat().st_size > 0
    report = json.loads((tmp_path / "dispersion.json").read_text())
    assert report["flights"] == 12 and report["failed"] == 0
    # the table's numbers are the flights': the final altitudes against a one-by-one loop
    rows = {r["quantity"]: r for r in report["summary"]}
    p = dispersion.parameters(3, 0, 12)
    ens = dispersion.fly(12, seed=3, t1=0.5, h=0.05, workers=1)
    table = dispersion.flight_table(ens.t, ens.y)
    assert rows["altitude (m)"]["mean"] == pytest.approx(table[:, 2].mean(), rel=1e-14)
    first = lf.solve_second_order(lambda t, q, v: dispersion.accel(t, q, v, {k: x[0] for k, x in
                                                                             p.items()}),
                                  dispersion.BUNDLE.unpack(dispersion.initial_states(p))[0][0],
                                  np.zeros(6), (0.0, 0.5), h=0.05, group=lf.SE3,
                                  method="rkmk4_opt")
    # one flight alone against its row of the batch: the same steps, to round-off
    np.testing.assert_allclose(first.g[-1, :3, 3] * [1, 1, -1], table[0, :3], rtol=0, atol=1e-12)
    # --monte-carlo is the multirotor's
    with pytest.raises(SystemExit):
        main(["simulate", "pendulum", "--monte-carlo", "3"])


def test_dispersion_draws_do_not_depend_on_the_chunking():
    from lieflow.examples import dispersion

    whole = dispersion.parameters(5, 0, 40)
    for a, b in ((0, 1), (7, 19), (39, 40)):
        part = dispersion.parameters(5, a, b)
        for key, value in whole.items():
            np.testing.assert_array_equal(part[key], value[a:b])
    # nominal parameters make the batched model the shipped multirotor, exactly
    from lieflow.examples import multirotor as mr
    nominal = {"mass": np.full(3, mr.MASS), "inertia": np.tile(mr.INERTIA_ROT, (3, 1)),
               "thrust_gain": np.ones(3), "tilt": np.zeros((3, 3)), "wind": np.zeros((3, 3)),
               "gust": np.zeros((3, 3)), "phase": np.zeros(3)}
    rng = np.random.default_rng(1)
    q, v = lf.SE3.exp(0.3 * rng.normal(size=(3, 6))), rng.normal(size=(3, 6))
    np.testing.assert_array_equal(dispersion.accel(1.3, q, v, nominal),
                                  np.stack([mr.accel(1.3, q[i], v[i]) for i in range(3)]))


# --- what a new user met: failures in chunks, stores, reducers (review of the ensembles) ---

def test_reducers_keep_a_failed_chunks_trajectories_in_their_places(problem, reference):
    # a chunk whose generator raised is NaN after its last step, so Gather keeps its rows
    # (NaN) where they belong, Moments leaves them out, Histogram counts them as NaN
    bad = (problem["args"] >= 1.0) & (problem["args"] < 1.02)
    lost = np.unique(np.flatnonzero(bad) // 30)  # the chunks of 30 that raise
    rows = np.concatenate([np.arange(30 * c, 30 * c + 30) for c in lost])
    gather = lf.solve_ensemble(**{**problem, "generator": raising_gain}, chunk_size=30, workers=1,
                               reduce=reducers.Gather(lambda t, y: y[-1, :, 0, 0]))
    assert not gather.success and gather.reduced.shape == (N,)
    kept = np.setdiff1d(np.arange(N), rows)
    np.testing.assert_array_equal(gather.reduced[kept], reference.y[-1, kept, 0, 0])
    assert np.isnan(gather.reduced[rows]).all()
    moments = lf.solve_ensemble(**{**problem, "generator": raising_gain}, chunk_size=30, workers=1,
                                reduce=reducers.Moments())
    assert moments.reduced["count"] == N - rows.size
    hist = lf.solve_ensemble(**{**problem, "generator": raising_gain}, chunk_size=30, workers=1,
                             reduce=reducers.Histogram(lambda t, y: y[-1, :, 0, 0], [-1.0, 1.0]))
    assert hist.reduced["nan"] == rows.size and hist.reduced["counts"].sum() == N - rows.size


def test_extrema_of_no_finite_value_is_nan_at_index_minus_one():
    r = reducers.Extrema(lambda t, y: y)
    from types import SimpleNamespace

    partial = r.chunk(SimpleNamespace(t=np.zeros(1), y=np.full((3, 2), np.nan)), 4)
    out = r.finish(partial)
    assert np.isnan(out["min"]).all() and np.isnan(out["max"]).all()
    assert (out["argmin"] == -1).all() and (out["argmax"] == -1).all()


def test_a_chunk_whose_generator_raised_is_not_stored_and_is_solved_again(tmp_path, problem,
                                                                            reference):
    first = lf.solve_ensemble(**{**problem, "generator": raising_gain}, chunk_size=30, workers=1,
                              store=tmp_path)
    assert not first.success
    stored = len(list(tmp_path.glob("chunk_*.npz")))
    assert stored == 5 - len(first.failures)  # the chunks that ran to t1 only
    again = lf.solve_ensemble(**problem, chunk_size=30, workers=1, store=tmp_path)  # cause fixed
    assert again.success
    np.testing.assert_array_equal(again.y, reference.y)


def test_a_failure_at_a_later_chunks_first_call_is_that_chunks(problem, reference):
    # the first chunk's first call shows mistakes in the generator; another chunk's failure
    # there is its trajectories' (their data), not the whole ensemble's
    def picky(t, y, gain):
        if np.any(gain > 1.4):
            raise ValueError("gain out of range")
        return gained(t, y, gain)

    ens = lf.solve_ensemble(**{**problem, "generator": picky}, chunk_size=50, workers=1)
    assert not ens.success and "gain out of range" in ens.message
    np.testing.assert_array_equal(np.concatenate([f.indices for f in ens.failures]),
                                  np.arange(100, 150))
    np.testing.assert_array_equal(ens.y[:, :100], reference.y[:, :100])
    with pytest.raises(TypeError, match="its first call"):  # in the first chunk: a mistake
        lf.solve_ensemble(**{**problem, "generator": picky, "args": problem["args"] + 1.0},
                          chunk_size=50, workers=1)


def test_a_negative_args_axis_cuts_along_that_axis(problem, reference):
    wide = np.vstack([problem["args"]] * 3)  # (3, N): trajectories along the last axis

    def first_row(t, y, gains):
        return gained(t, y, gains[0])

    for size in (None, 40):
        ens = lf.solve_ensemble(**{**problem, "generator": first_row, "args": wide}, args_axis=-1,
                                chunk_size=size, workers=1)
        np.testing.assert_array_equal(ens.y, reference.y)


def test_store_fingerprint_sees_every_edge_and_the_reducers_code(tmp_path, problem):
    e1 = np.linspace(-1, 1, 2001)  # long: repr abbreviates it
    e2 = e1.copy()
    e2[500:1500] = np.linspace(e1[500], 0.9 * e1[1500], 1000)
    assert repr(e1) == repr(e2)

    def quantity(t, y):
        return y[-1, :, 0, 0]

    lf.solve_ensemble(**problem, reduce=reducers.Histogram(quantity, e1), store=tmp_path,
                      chunk_size=50, workers=1)
    with pytest.raises(ValueError, match="another run"):
        lf.solve_ensemble(**problem, reduce=reducers.Histogram(quantity, e2), store=tmp_path,
                          chunk_size=50, workers=1)
    with pytest.raises(ValueError, match="another run"):  # same name, other code
        lf.solve_ensemble(**problem, reduce=reducers.Histogram(lambda t, y: y[-1, :, 1, 1], e1),
                          store=tmp_path, chunk_size=50, workers=1)


def test_store_paths_that_cannot_be_stores(tmp_path, problem):
    afile = tmp_path / "a.txt"
    afile.write_text("x")
    with pytest.raises(ValueError, match="is a file"):
        lf.solve_ensemble(**problem, store=afile, workers=1)
    with pytest.raises(ValueError, match="other files"):
        lf.solve_ensemble(**problem, store=tmp_path, workers=1)
    damaged = tmp_path / "damaged"
    damaged.mkdir()
    (damaged / "run.json").write_text("{not json")
    with pytest.raises(ValueError, match="damaged run.json"):
        lf.solve_ensemble(**problem, store=damaged, workers=1)


def test_more_bad_options(problem):
    with pytest.raises(TypeError, match=r"an instance: Moments\(\.\.\.\)"):
        lf.solve_ensemble(**problem, reduce=reducers.Moments)
    for retries in (-1, 1.5, "x", True):
        with pytest.raises(ValueError, match="retries"):
            lf.solve_ensemble(**problem, retries=retries)
    with pytest.raises(ValueError, match="size"):
        sampling.normal(1, 0, 3, size=-1)


def test_a_closed_client_is_named(problem):
    cluster = distributed.LocalCluster(n_workers=1, processes=False, dashboard_address=":0")
    c = distributed.Client(cluster)
    c.close()
    cluster.close()
    with pytest.raises(ValueError, match="client is closed"):
        lf.solve_ensemble(**problem, client=c)


def test_store_fingerprint_of_the_same_code_compiled_twice_is_the_same():
    # a function's code objects print with their address (a comprehension's is nested in
    # the function's constants): the fingerprint takes their bytes, so the same source in
    # another process (here: compiled again) resumes its store
    from lieflow import chunking

    source = "def quantity(t, y):\n    return [v * 2.0 for v in y[-1, :, 0, 0]]\n"
    made = []
    for _ in range(2):
        scope = {}
        exec(compile(source, "<reducer>", "exec"), scope)
        made.append(scope["quantity"])
    assert made[0].__code__ is not made[1].__code__
    assert chunking.fingerprint(reducers.Gather(made[0])) == chunking.fingerprint(reducers.Gather(made[1]))
    other = source.replace("2.0", "3.0")
    scope = {}
    exec(compile(other, "<reducer>", "exec"), scope)
    assert chunking.fingerprint(reducers.Gather(scope["quantity"])) != \
        chunking.fingerprint(reducers.Gather(made[0]))
