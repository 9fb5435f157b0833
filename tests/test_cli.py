"""The ``lieflow`` command line: Figure 1 (``--quick``), convergence, simulate, methods, errors,
and the check for matplotlib before a plotting subcommand computes."""

import contextlib
import csv
import io
import json
import os
import subprocess
import sys

import numpy as np
import pytest
from matplotlib.image import imread

import lieflow as lf
from lieflow import cli
from lieflow.examples import example23, figure1, pendulum
from lieflow.examples.registry import SIMULATIONS, STUDIES
from lieflow.examples.studies import convergence
from lieflow.plotting import MissingDependency, require

QUICK_STEPS = figure1.STEPS[:-1]
LIE_METHODS = [m for m in figure1.METHODS if m != "rk4"]


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    """``lieflow figure1 --quick`` run once: (folder, printed text, parsed JSON)."""
    out = tmp_path_factory.mktemp("figure1")
    text = io.StringIO()
    with contextlib.redirect_stdout(text):
        assert cli.main(["figure1", "--quick", "--out", str(out)]) == 0
    return out, text.getvalue(), json.loads((out / "figure1.json").read_text())


def errors(result, method):
    """Errors of ``method`` ordered from the largest step to the smallest."""
    return [r["error"] for r in sorted(result["rows"], key=lambda r: -r["h"]) if r["method"] == method]


@pytest.mark.slow
def test_figure1_writes_files_that_parse(quick):
    out, text, result = quick
    assert (out / "figure1.png").stat().st_size > 10_000
    with open(out / "figure1.csv", newline="") as f:
        table = list(csv.DictReader(f))
    assert len(table) == len(result["rows"]) == len(figure1.METHODS) * len(QUICK_STEPS)
    assert {(r["method"], float(r["h"])) for r in table} == {
        (m, h) for m in figure1.METHODS for h in QUICK_STEPS}
    for row_csv, row_json in zip(table, result["rows"]):
        assert float(row_csv["error"]) == row_json["error"]
        assert int(row_csv["steps"]) == row_json["steps"]
    np.testing.assert_allclose(result["y0"], example23.Y0, rtol=0, atol=1e-15)
    assert result["truth"]["source"].startswith("DOP853")
    np.testing.assert_allclose(result["truth"]["R"], example23.reference(), rtol=0, atol=1e-15)
    assert result["t_span"] == [0.0, 10.0]
    assert "truth: DOP853" in text and "wrote" in text
    for method in figure1.METHODS:
        assert method in text


@pytest.mark.parametrize("method", figure1.METHODS)
@pytest.mark.slow
def test_json_rows_agree_with_direct_solve(quick, method):
    result = quick[2]
    truth = np.array(result["truth"]["R"])
    for h in (0.2, 0.1):
        row = next(r for r in result["rows"] if r["method"] == method and r["h"] == h)
        sol = lf.solve(example23.generator, np.array(result["y0"]), (0.0, 10.0), h=h, method=method,
                       action=lf.LeftAction(lf.SO3))
        assert row["steps"] == len(sol.t) - 1
        assert row["error"] == pytest.approx(example23.error(truth, sol.y[-1]), rel=1e-9)
        assert row["det_error"] == pytest.approx(abs(np.linalg.det(sol.y[-1]) - 1), rel=1e-6, abs=1e-15)
        assert row["seconds"] > 0


@pytest.mark.slow
def test_figure_has_the_two_log_log_panels(quick):
    out, _, result = quick
    fig = figure1.plot(result)
    assert len(fig.axes) == 2
    left, right = fig.axes
    for ax in fig.axes:
        assert ax.get_xscale() == ax.get_yscale() == "log"
        assert ax.get_xlabel() and ax.get_ylabel() and ax.get_legend() is not None
    assert len(left.get_lines()) == len(figure1.METHODS)
    assert "time" in left.get_xlabel() and "step" in right.get_xlabel()
    image = imread(out / "figure1.png")
    assert image.ndim == 3 and image.shape[1] > 1.5 * image.shape[0]  # two panels side by side


@pytest.mark.parametrize("method", figure1.METHODS)
@pytest.mark.slow
def test_errors_fall_as_h_falls(quick, method):
    e = errors(quick[2], method)
    assert all(a > b for a, b in zip(e, e[1:])), e


@pytest.mark.slow
def test_rk4_leaves_so3_and_the_lie_methods_do_not(quick):
    rows = quick[2]["rows"]
    for h in QUICK_STEPS:
        det = {r["method"]: r["det_error"] for r in rows if r["h"] == h}
        lie = max(det[m] for m in LIE_METHODS)
        assert lie < 1e-13  # round-off, after up to 10^4 steps
        assert det["rk4"] > 1e-12 and det["rk4"] > 100 * lie
    rk4 = [r["det_error"] for r in sorted(rows, key=lambda r: -r["h"]) if r["method"] == "rk4"]
    assert all(a > b for a, b in zip(rk4, rk4[1:]))  # falls with h, at about rk4's order


def test_full_truth_is_rkmk6_at_1e4_and_its_own_row_has_error_zero():
    # the full experiment's bookkeeping, on stand-in runs (the real one takes minutes)
    R6, R4 = example23.run("rkmk6", 0.01)[0], example23.run("rk4", 0.1)[0]
    results = {figure1.TRUTH: (R6, 9.0), ("rk4", 0.1): (R4, 0.01)}
    ref = figure1.truth(results, quick=False)
    assert ref["source"] == "rkmk6, h = 0.0001" and ref["R"] is R6
    assert ref["distance_to_dop853"] == example23.error(example23.reference(), R6)
    table = figure1.rows(results, ref)
    assert [r["error"] for r in table] == [0.0, example23.error(R6, R4)]
    assert [r["steps"] for r in table] == [100_000, 100]
    times = {"target": 1e-8, **dict.fromkeys(figure1.METHODS, 1.0)}
    text = figure1.format_table({"y0": example23.Y0, "truth": ref, "rows": table,
                                 "total_seconds": 9.0, "time_to_error": times})
    assert "(truth)" in text and "distance between the truth and DOP853" in text


def test_time_to_error_interpolates_between_bracketing_runs():
    table = [{"method": "m", "error": 1e-6, "seconds": 1.0},
             {"method": "m", "error": 1e-10, "seconds": 100.0}]
    assert figure1.time_to_error(table, "m", 1e-8) == pytest.approx(10.0)
    assert np.isnan(figure1.time_to_error(table, "m", 1e-12))


def test_convergence_prints_orders_and_plots(tmp_path, capsys):
    argv = ["convergence", "example23", "--methods", "cg3", "rkmk4", "--out", str(tmp_path)]
    assert cli.main(argv) == 0
    assert (tmp_path / "convergence_example23.png").stat().st_size > 10_000
    printed = capsys.readouterr().out
    assert "observed" in printed and "cg3" in printed
    rows = convergence(STUDIES["example23"](), ["cg3", "rkmk4"])
    last = {r["method"]: r["observed"] for r in rows}
    assert abs(last["cg3"] - 3) < 0.3 and abs(last["rkmk4"] - 4) < 0.3


@pytest.mark.parametrize("problem", ["pendulum", "rigid-body"])
def test_convergence_of_the_other_first_order_examples(problem):
    rows = convergence(STUDIES[problem](), ["rkmk4"])
    assert abs(rows[-1]["observed"] - 4) < 0.3


@pytest.mark.parametrize("problem,order", [("multirotor", 4), ("suav", 4), ("free-rigid-body", 4),
                                           ("heavy-top", 4)])
def test_convergence_of_second_order_examples(problem, order):
    rows = convergence(STUDIES[problem](), ["rkmk4_opt"])
    assert abs(rows[-1]["observed"] - order) < 0.3


@pytest.mark.parametrize("example", ["multirotor", "suav"])
def test_simulate_runs_the_second_order_examples_with_our_options(example, tmp_path, capsys):
    plot = tmp_path / f"{example}.png"
    assert cli.main(["simulate", example, "--t1", "1", "--method", "cf4", "--h", "0.05",
                     "--plot", str(plot)]) == 0
    printed = capsys.readouterr().out
    assert "cf4, h = 0.05, t in [0, 1]: 20 steps" in printed and "error against DOP853" in printed
    assert plot.stat().st_size > 10_000


@pytest.mark.parametrize("example", ["pendulum", "rigid-body"])
def test_simulate_prints_a_summary_and_draws(example, tmp_path, capsys):
    plot = tmp_path / f"{example}.png"
    assert cli.main(["simulate", example, "--t1", "2", "--method", "cf4", "--h", "0.05",
                     "--plot", str(plot)]) == 0
    printed = capsys.readouterr().out
    assert "method cf4, 40 steps to t = 2" in printed and f"wrote {plot}" in printed
    assert plot.stat().st_size > 10_000


def test_methods_lists_every_method(capsys):
    assert cli.main(["methods"]) == 0
    printed = capsys.readouterr().out
    assert printed.strip() == cli.methods_table()
    for row in lf.methods():
        assert f"| {row['name']} " in printed


@pytest.mark.parametrize("argv", [
    ["figure1", "--bogus"],
    ["figure1", "--quick", "extra"],
    ["convergence"],
    ["convergence", "nowhere"],
    ["convergence", "example23", "--methods", "rk5"],
    ["simulate", "pendulum", "--h", "-0.1"],
    ["simulate", "pendulum", "--t1", "ten"],
    ["simulate", "pendulum", "--method", "nope"],
    ["simulate", "moon"],
    ["methods", "--all"],
    ["frobnicate"],
    [],
    # a figure that cannot be written is named before anything is computed
    ["simulate", "imu", "--plot", "/nonexistent-folder/x.png"],
    ["simulate", "pendulum", "--plot", "run.json"],
    # an output folder that is a file, or below one
    ["figure1", "--quick", "--out", __file__],
    ["convergence", "example23", "--out", __file__ + "/sub"],
    # a folder that cannot be created or written, a figure file that is a folder or lies
    # below a file, options of --monte-carlo without it
    ["convergence", "pendulum", "--out", "/proc/lieflow-out"],
    ["simulate", "pendulum", "--plot", "/proc/x.png"],
    ["simulate", "pendulum", "--plot", os.path.dirname(__file__)],
    ["simulate", "pendulum", "--plot", __file__ + "/x.png"],
    ["simulate", "pendulum", "--workers", "2"],
    ["simulate", "multirotor", "--monte-carlo", "2", "--workers", "0"],
])
def test_bad_options_give_one_line_and_status_2(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(argv)
    assert exc.value.code == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and "error:" in lines[0], captured.err


@pytest.mark.parametrize("argv,words", [
    ([], ["figure1", "convergence", "simulate", "methods"]),
    (["figure1"], ["--out", "--quick", "DOP853"]),
    (["convergence"], ["PROBLEM", "--methods", "--out", "example23"]),
    (["simulate"], ["EXAMPLE", "--t1", "--method", "--h", "--plot", "multirotor", "suav"]),
    (["methods"], ["commutators"]),
])
def test_help_explains_the_options(argv, words, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(argv + ["--help"])
    assert exc.value.code == 0
    printed = capsys.readouterr().out
    for word in words:
        assert word in printed


def test_python_dash_m_exit_status():
    ok = subprocess.run([sys.executable, "-m", "lieflow", "methods"], capture_output=True, text=True)
    assert ok.returncode == 0 and "rkmk4_opt" in ok.stdout
    bad = subprocess.run([sys.executable, "-m", "lieflow", "simulate", "pendulum", "--h", "0"],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1


def test_the_subcommands_offer_what_the_examples_expose():
    parser = cli.build_parser()
    assert parser.parse_args(["convergence", "heavy-top"]).problem == "heavy-top"
    assert set(STUDIES) == {"example23", "pendulum", "rigid-body", "multirotor", "suav",
                            "pendulum2", "heavy-top", "free-rigid-body", "spacecraft"}
    assert set(SIMULATIONS) == (set(STUDIES) - {"example23"}) | {"imu"}  # imu: no study


MISSING = 'matplotlib is missing; install the plot extra: pip install "lieflow[plot]"'


def refuse(*args, **kwargs):
    raise AssertionError("computed although matplotlib is missing")


@pytest.mark.parametrize("argv", [
    ["figure1", "--quick"],
    ["convergence", "pendulum"],
    ["simulate", "pendulum", "--plot", "run.png"],
    ["simulate", "heavy-top", "--plot", "run.png"],
])
def test_without_matplotlib_a_plot_gives_one_line_and_status_2_before_computing(
        argv, tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # `import matplotlib` raises ImportError
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(figure1, "experiment", refuse)
    for registry in (STUDIES, SIMULATIONS):
        for name in registry:
            monkeypatch.setitem(registry, name, refuse)
    with pytest.raises(SystemExit) as exc:
        cli.main(argv + (["--out", str(tmp_path)] if argv[0] != "simulate" else []))
    assert exc.value.code == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err == f"lieflow {argv[0]}: {MISSING}\n"
    assert list(tmp_path.iterdir()) == []  # nothing written either


def test_without_matplotlib_the_examples_refuse_before_computing(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    monkeypatch.setattr(pendulum, "run", refuse)
    with pytest.raises(MissingDependency, match="plot extra"):
        pendulum.simulate(plot=tmp_path / "run.png")
    with pytest.raises(MissingDependency, match="plot extra"):
        figure1.main(tmp_path, quick=True)
    assert list(tmp_path.iterdir()) == []


def test_without_matplotlib_simulate_runs_when_no_plot_is_asked(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    assert cli.main(["simulate", "pendulum", "--t1", "1"]) == 0
    assert "method rkmk4, 20 steps to t = 1" in capsys.readouterr().out


def test_simulate_without_plot_does_not_import_matplotlib():
    code = ("import sys; from lieflow import cli\n"
            "for name in ('pendulum', 'multirotor'):\n"
            "    cli.main(['simulate', name, '--t1', '0.5', '--h', '0.05'])\n"
            "cli.main(['methods'])\n"
            "assert 'matplotlib' not in sys.modules, 'matplotlib was imported'\n")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr


def test_require_names_the_extra(monkeypatch):
    assert require("math", "core") is __import__("math")
    monkeypatch.setitem(sys.modules, "tqdm", None)
    with pytest.raises(MissingDependency) as exc:
        require("tqdm", "progress")
    assert str(exc.value) == 'tqdm is missing; install the progress extra: pip install "lieflow[progress]"'
    assert isinstance(exc.value, ImportError)
