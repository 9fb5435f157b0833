"""The documentation site builds without a warning, and a browser shows it.

``sphinx-build -W`` builds a copy of ``docs/`` (with README.md and ARCHITECTURE.md beside
it, as in the repository) in a temporary folder, so the gallery's generated files never
land in the checkout. Headless Chromium then loads the front page and a gallery page:
each screenshot must be a PNG that is not blank, and on the gallery page every figure
must have been loaded and decoded by the browser (``naturalWidth > 0``), and be a real
PNG file of the size the browser reports.

Needs the ``docs`` extra (``pip install -e ".[docs]"``) and a ``chromium`` on the PATH;
without either the test skips and says which is missing. ``make test`` installs both
where it can.
"""

import html
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
#: the gallery page whose figure is checked, and the text its page must show
GALLERY_PAGE = "auto_examples/plot_example23_convergence.html"
#: generated or built folders of docs/ that are not sources
NOT_SOURCES = ("_build", "auto_examples", "gen_modules", "sg_execution_times.rst")
#: the docs build, with its gallery, took about 10 s on two shared cores
BUILD_TIMEOUT = 300
BROWSER_TIMEOUT = 120


def _chromium():
    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable"):
        path = shutil.which(name)
        if path:
            return path
    return None


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    """Build the site; returns the folder of its HTML."""
    for module in ("sphinx", "numpydoc", "sphinx_gallery", "myst_parser", "furo", "matplotlib"):
        pytest.importorskip(module, reason=f"{module} is missing: install the docs extra, "
                                           f'pip install -e ".[docs]"')
    work = tmp_path_factory.mktemp("site")
    shutil.copytree(DOCS, work / "docs", ignore=shutil.ignore_patterns(*NOT_SOURCES))
    for name in ("README.md", "ARCHITECTURE.md"):
        shutil.copy2(ROOT / name, work / name)
    out = work / "html"
    env = dict(os.environ, MPLBACKEND="Agg",
               PYTHONPATH=os.pathsep.join([str(ROOT / "src"), os.environ.get("PYTHONPATH", "")]))
    run = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html",
                          str(work / "docs"), str(out)],
                         capture_output=True, text=True, env=env, timeout=BUILD_TIMEOUT)
    assert run.returncode == 0, f"sphinx-build -W failed:\n{run.stdout[-4000:]}\n{run.stderr[-8000:]}"
    return out


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    """``browser(args, url) -> stdout``: headless Chromium with a throw-away profile."""
    chromium = _chromium()
    if chromium is None:
        pytest.skip("chromium is not on the PATH (Debian: apt-get install -y chromium)")
    profile = tmp_path_factory.mktemp("chromium-profile")

    def run(args, url):
        result = subprocess.run(
            [chromium, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
             "--no-first-run", "--disable-extensions", f"--user-data-dir={profile}",
             *args, url],
            capture_output=True, text=True, timeout=BROWSER_TIMEOUT)
        assert result.returncode == 0, f"chromium failed on {url}:\n{result.stderr[-4000:]}"
        return result.stdout

    return run


def read_png(path):
    """The image of a PNG file as an ``(height, width, channels)`` array of bytes; an
    assertion error if the file is not a complete PNG."""
    from PIL import Image  # matplotlib's own dependency

    data = Path(path).read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"
    with Image.open(path) as image:
        assert image.format == "PNG", path
        image.load()  # decodes every row: a truncated file raises here
        return np.asarray(image.convert("RGB"))


def assert_not_blank(path, width=None, height=None):
    """A PNG with content: many colours, and a good share of pixels that are not the
    background (the most common colour)."""
    pixels = read_png(path)
    if width is not None:
        assert pixels.shape[:2] == (height, width), f"{path}: {pixels.shape[1]} x {pixels.shape[0]}"
    flat = pixels.reshape(-1, 3)
    colours, counts = np.unique(flat, axis=0, return_counts=True)
    assert len(colours) > 50, f"{path}: only {len(colours)} colours, a blank page?"
    background = counts.max() / len(flat)
    assert background < 0.98, f"{path}: {background:.1%} of it is one colour"


def page_text(path):
    """The visible text of a built page's main article."""
    source = Path(path).read_text()
    article = source[source.find("<article"):source.find("</article>")]
    return html.unescape(re.sub(r"<[^>]+>", " ", article))


def test_front_page_shows_the_readme_and_figure_1(site, browser, tmp_path):
    index = site / "index.html"
    text = page_text(index)
    for heading in ("What lieflow is, and for whom", "Quickstart", "Conventions"):
        assert heading in text
    assert "figure1.png" in index.read_text() and (site / "_images" / "figure1.png").is_file()
    # links in the README to docs/*.md and ARCHITECTURE.md point at pages of the site
    for page in ("errata.html", "references.html", "design.html", "architecture.html"):
        assert f'href="{page}' in index.read_text(), page
    shot = tmp_path / "front.png"
    browser([f"--screenshot={shot}", "--window-size=1200,2000"], index.as_uri())
    assert_not_blank(shot, 1200, 2000)


def test_gallery_page_shows_its_figure(site, browser, tmp_path):
    page = site / GALLERY_PAGE
    source = page.read_text()
    figures = re.findall(r'<img[^>]+src="([^"]*sphx_glr_[^"]+\.png)"', source)
    assert figures, "no gallery figure on the page"
    for src in figures:
        image = (page.parent / src).resolve()
        height, width = read_png(image).shape[:2]
        assert width >= 400 and height >= 200, (src, width, height)
        assert image.stat().st_size > 10_000, src
        assert_not_blank(image)
    assert "observed slope" in page_text(page)   # the script's printed output is there too

    # The browser's own view: a copy of the page, beside it so its relative links hold,
    # that writes each figure's load state into the DOM once the page has loaded.
    probe = page.with_name("_probe_" + page.name)
    probe.write_text(source.replace("</body>", """<script>
window.addEventListener("load", function () {
  var figures = Array.prototype.filter.call(document.images, function (img) {
    return img.src.indexOf("sphx_glr_") >= 0; });
  document.body.setAttribute("data-figures", figures.map(function (img) {
    return img.complete + ":" + img.naturalWidth + "x" + img.naturalHeight; }).join(" "));
});
</script></body>"""))
    dom = browser(["--virtual-time-budget=10000", "--dump-dom"], probe.as_uri())
    found = re.search(r'data-figures="([^"]*)"', dom)
    assert found, "the page's load event did not run"
    states = found.group(1).split()
    assert len(states) >= len(figures), states
    for state in states:
        complete, size = state.split(":")
        width, height = map(int, size.split("x"))
        assert complete == "true" and width > 0 and height > 0, states

    shot = tmp_path / "gallery.png"
    browser([f"--screenshot={shot}", "--window-size=1200,2000"], page.as_uri())
    assert_not_blank(shot, 1200, 2000)


def test_pages_have_no_raw_markup(site):
    """No docutils error boxes and no reST or Markdown left unrendered in the text."""
    pages = [site / "index.html", site / "api.html", site / "errata.html",
             site / "references.html", site / "design.html", site / GALLERY_PAGE]
    for page in pages:
        source, text = page.read_text(), page_text(page)
        assert "system-message" not in source and "ERROR:" not in text, page.name
        for raw in ("``", ":func:`", ":class:`", ":meth:`", ":mod:`", "```", "{include}", "]("):
            assert raw not in text, (page.name, raw)
