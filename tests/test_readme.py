"""README.md: every ```python block runs, and its methods table is ``lieflow methods``."""

import re
from pathlib import Path

import pytest

import lieflow as lf
from lieflow import cli

TEXT = (Path(__file__).resolve().parents[1] / "README.md").read_text()
BLOCKS = re.findall(r"^```python\n(.*?)^```$", TEXT, flags=re.M | re.S)


def test_readme_starts_with_make_demo_and_make_test():
    first = re.search(r"```\w*\n(.*?)```", TEXT, flags=re.S).group(1)
    assert first.startswith("make demo") and "\nmake test" in first


def test_readme_has_python_blocks():
    assert len(BLOCKS) >= 2


@pytest.mark.parametrize("index", range(len(BLOCKS)))
def test_python_block_runs(index):
    exec(compile(BLOCKS[index], f"README.md python block {index}", "exec"), {"__name__": "readme"})


def test_methods_table_is_lieflow_methods():
    table = re.search(r"<!-- methods-table.*?-->\n(.*?)\n<!-- /methods-table -->", TEXT, flags=re.S)
    assert table is not None, "README.md lost its methods-table markers"
    assert table.group(1) == cli.methods_table(), "regenerate it with `lieflow methods`"
    names = [line.split("|")[1].strip() for line in table.group(1).splitlines()[2:]]
    assert names == [row["name"] for row in lf.methods()]


def test_readme_shows_figure1():
    assert "![Figure 1](docs/figure1.png)" in TEXT
    assert (Path(__file__).resolve().parents[1] / "docs" / "figure1.png").stat().st_size > 10_000
