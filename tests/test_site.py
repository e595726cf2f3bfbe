"""The course's website in a real browser: every page, offline, in headless Chromium.

The site is built once for the module (:func:`quadlab.site.build_site` into a temporary folder,
about 15 s on two cores) and served by a ``http.server`` on 127.0.0.1. Playwright drives
Debian's ``chromium`` (its own browser download is not used) through every HTML page and checks
what a reader would meet: no request that fails, none to any other host, no console error,
every image loaded, every link inside the site pointing at a page and anchor that exist; and
that the search page finds "RK4".

Skipped, with the reason, without the ``site`` extra (Sphinx, myst-nb, furo), without the
``playwright`` package or without a Chromium binary (``QUADLAB_CHROMIUM`` names another one).
"""

from __future__ import annotations

import functools
import html.parser
import importlib.metadata
import re
import subprocess
import sys
import threading
import urllib.parse
from collections.abc import Iterator
from dataclasses import dataclass, field
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest
from _browser import launch_chromium, skip_without_chromium

from quadlab import site as quadlab_site

# Any host but this machine's fails at once, in the browser itself: a request to one is noted
# (Reader._request) and cannot hang on a network that is not there.
SITE_CHROMIUM_ARGS = ("--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1",)
# Sphinx's own napoleon uses an interface that Sphinx has deprecated: nothing for the site to do.
pytestmark = pytest.mark.filterwarnings(
    "ignore:The mapping interface for autodoc options:PendingDeprecationWarning"
)
PAGE_LOAD = 30.0  # [s] a ceiling for one page; a page takes well under a second
SEARCH = 20.0  # [s] for the search page to load its index and list the results


# ---------------------------------------------------------------------------------------------
# Fixtures: the site, its server, the browser
# ---------------------------------------------------------------------------------------------


def _need_site_tools() -> None:
    for module in ("sphinx", "myst_nb", "furo"):
        pytest.importorskip(module, reason=f"{module} is not installed (pip install -e '.[site]')")
    try:
        importlib.metadata.distribution("sphinx-mathjax-offline")
    except importlib.metadata.PackageNotFoundError:
        pytest.skip("sphinx-mathjax-offline (MathJax for the site) is not installed "
                    "(pip install -e '.[site]')")


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The site, built once for every test of the module."""
    _need_site_tools()
    out = tmp_path_factory.mktemp("site") / "site"
    # One process: Sphinx's parallel build forks, and pytest may hold threads (kernels) by now.
    return quadlab_site.build_site(out, jobs=1)


class _QuietHandler(SimpleHTTPRequestHandler):
    def log_message(self, format: str, *args) -> None:
        pass


@pytest.fixture(scope="module")
def server(built: Path) -> Iterator[str]:
    """The site over HTTP on 127.0.0.1 (a free port); its address, with a final slash."""
    handler = functools.partial(_QuietHandler, directory=str(built))
    httpd = ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{httpd.server_address[1]}/"
    finally:
        httpd.shutdown()
        httpd.server_close()
        thread.join(10)


@pytest.fixture(scope="module")
def browser():
    """Headless Chromium through Playwright, closed after the module's tests."""
    pytest.importorskip("playwright.sync_api", reason="the playwright package is not installed")
    skip_without_chromium()
    with launch_chromium(SITE_CHROMIUM_ARGS) as chromium:
        yield chromium


# ---------------------------------------------------------------------------------------------
# What one page does in the browser
# ---------------------------------------------------------------------------------------------


@dataclass
class Visit:
    """What the browser met on one page."""

    page: str
    foreign: list[str] = field(default_factory=list)  # requests to another host
    failed: list[str] = field(default_factory=list)  # failed requests, 4xx/5xx answers
    console: list[str] = field(default_factory=list)  # console errors, uncaught exceptions
    broken_images: list[str] = field(default_factory=list)
    links: list[str] = field(default_factory=list)  # absolute URLs of every <a href>

    def problems(self) -> list[str]:
        found = [f"request to another host: {u}" for u in self.foreign]
        found += [f"failed request: {u}" for u in self.failed]
        found += [f"console: {m}" for m in self.console]
        found += [f"image not loaded: {u}" for u in self.broken_images]
        return [f"{self.page}: {p}" for p in found]


# Every image of the page loaded (none left lazy), then those that have no pixels.
_BROKEN_IMAGES = """async () => {
    const images = [...document.images];
    images.forEach(img => { img.loading = 'eager'; });
    await Promise.all(images.map(img => img.complete ? null
        : new Promise(done => { img.addEventListener('load', done);
                                img.addEventListener('error', done); })));
    return images.filter(img => !(img.complete && img.naturalWidth > 0))
        .map(img => img.currentSrc || img.src);
}"""
_LINKS = "() => [...document.querySelectorAll('a[href]')].map(a => a.href)"
# MathJax typesets after the load event (and loads its fonts then): wait for it to finish.
_MATHJAX_DONE = """async () => {
    if (window.MathJax && MathJax.startup && MathJax.startup.promise) {
        await MathJax.startup.promise;
    }
    return true;
}"""


def _local(url: str, base: str) -> bool:
    return url.startswith(base) or url.startswith(("data:", "blob:", "about:"))


class Reader:
    """One browser tab that reads the site page after page and records what each one does.

    The tab is kept from page to page, as a reader's is: what a page loaded is in the cache
    for the next, so each file is fetched (and checked) once, and a page takes about half a
    second.
    """

    def __init__(self, browser, base: str) -> None:
        self.base = base
        self.context = browser.new_context(viewport={"width": 1280, "height": 900})
        self.tab = self.context.new_page()
        self.seen = Visit("")
        self.pending = _in_flight(self.tab)
        self.tab.on("request", self._request)
        self.tab.on("requestfailed",
                    lambda r: self.seen.failed.append(f"{r.url} ({r.failure})"))
        self.tab.on("response", lambda r: self.seen.failed.append(f"{r.url} ({r.status})")
                    if r.status >= 400 else None)
        self.tab.on("console",
                    lambda m: self.seen.console.append(m.text) if m.type == "error" else None)
        self.tab.on("pageerror", lambda e: self.seen.console.append(str(e)))

    def _request(self, request) -> None:
        if not _local(request.url, self.base):
            self.seen.foreign.append(request.url)  # it fails: no host but 127.0.0.1 resolves

    def visit(self, page: str) -> Visit:
        """Open ``page`` (a path under the site's address); what it requested and showed."""
        self.seen = Visit(page)
        self.tab.goto(self.base + page, wait_until="load", timeout=1e3 * PAGE_LOAD)
        self.tab.evaluate(_MATHJAX_DONE)
        self.seen.broken_images = self.tab.evaluate(_BROKEN_IMAGES)
        _settle(self.tab, self.pending)
        self.seen.links = self.tab.evaluate(_LINKS)
        return self.seen

    def close(self) -> None:
        self.context.close()


def _in_flight(tab) -> set:
    """The requests of ``tab`` in flight, kept up to date as Playwright reports them."""
    pending: set = set()
    tab.on("request", pending.add)
    tab.on("requestfinished", pending.discard)
    tab.on("requestfailed", pending.discard)
    return pending


def _settle(tab, pending: set, quiet_polls: int = 3, poll_ms: float = 50.0) -> None:
    """Wait until no request has been in flight for a few polls (fonts, scripts loaded late).

    Playwright's "networkidle" would wait 500 ms on every page; this waits 150 ms.
    """
    quiet, polls = 0, 0
    while quiet < quiet_polls:
        tab.wait_for_timeout(poll_ms)  # lets Playwright deliver the request events
        quiet = 0 if pending else quiet + 1
        polls += 1
        if polls * poll_ms > 1e3 * PAGE_LOAD:
            raise AssertionError(f"requests still in flight: {[r.url for r in pending]}")


class _Anchors(html.parser.HTMLParser):
    """The ids (and old-style ``<a name>``) of an HTML page."""

    def __init__(self) -> None:
        super().__init__()
        self.ids: set[str] = set()

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        for key, value in attrs:
            if value and (key == "id" or (tag == "a" and key == "name")):
                self.ids.add(value)


@functools.cache
def _anchors(path: Path) -> frozenset[str]:
    parser = _Anchors()
    parser.feed(path.read_text(encoding="utf-8"))
    return frozenset(parser.ids)


def _dead_link(url: str, base: str, root: Path) -> str | None:
    """Why an internal link does not resolve (None where it does, or is not internal)."""
    if not url.startswith(base):
        return None
    parts = urllib.parse.urlsplit(url)
    relative = urllib.parse.unquote(parts.path)[len(urllib.parse.urlsplit(base).path):]
    target = root / relative
    if target.is_dir():
        target = target / "index.html"
    if not target.is_file():
        return f"no file {relative or '/'}"
    fragment = urllib.parse.unquote(parts.fragment)
    if fragment and target.suffix == ".html" and fragment not in _anchors(target):
        return f"no anchor #{fragment} in {relative}"
    return None


def _text(page: str) -> str:
    """A page's text, without its tags (highlighted code is split into spans)."""
    return html.unescape(re.sub(r"<[^>]+>", "", page))


def _pages(root: Path) -> list[str]:
    """Every HTML page of the site, as paths relative to its root."""
    return sorted(
        p.relative_to(root).as_posix() for p in root.rglob("*.html")
        if not p.relative_to(root).parts[0].startswith("_")
    )


# ---------------------------------------------------------------------------------------------
# The tests
# ---------------------------------------------------------------------------------------------


def test_the_site_has_a_home_a_page_per_notebook_and_the_api(built: Path):
    pages = set(_pages(built))
    assert "index.html" in pages
    notebooks = sorted(p.stem for p in quadlab_site.NOTEBOOKS.glob("*.ipynb"))
    assert notebooks, "the course has notebooks"
    assert {f"notebooks/{n}.html" for n in notebooks} <= pages
    assert {f"api/{m}.html" for m in quadlab_site.api_modules()} <= pages
    assert {"api/index.html", "search.html", "genindex.html"} <= pages
    home = (built / "index.html").read_text(encoding="utf-8")
    text = _text(home)
    assert "python -m quadlab run" in text and "pytest --nbval" in text
    for name in notebooks:  # the course table links every notebook
        assert f'href="notebooks/{name}.html"' in home, name
    size = sum(p.stat().st_size for p in built.rglob("*") if p.is_file())
    assert size < 50 * 2**20, f"the site is {size / 2**20:.1f} MB"


def test_every_page_loads_offline_with_its_images_and_links(built: Path, server: str, browser):
    pages = _pages(built)
    problems: list[str] = []
    reader = Reader(browser, server)
    try:
        for page in pages:
            seen = reader.visit(page)
            problems += seen.problems()
            problems += [f"{page}: dead link {url}: {why}" for url in sorted(set(seen.links))
                         if (why := _dead_link(url, server, built))]
    finally:
        reader.close()
    assert not problems, f"{len(problems)} problem(s) on {len(pages)} pages:\n" + "\n".join(
        problems[:60]
    )


@pytest.mark.parametrize("scheme", ["http", "file"])
def test_the_search_page_finds_rk4(built: Path, server: str, browser, scheme: str):
    # Over file:// (the site opened from the disk) the results come without their summaries,
    # which a browser does not let a page fetch from the disk; still no error.
    base = server if scheme == "http" else built.as_uri() + "/"
    context = browser.new_context()
    try:
        tab = context.new_page()
        pending = _in_flight(tab)
        errors: list[str] = []
        tab.on("request", lambda r: None if _local(r.url, base)
               else errors.append(f"request to another host: {r.url}"))
        tab.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        tab.on("pageerror", lambda e: errors.append(str(e)))
        tab.goto(f"{base}search.html?q=RK4", wait_until="load")
        tab.wait_for_function(
            "() => document.querySelectorAll('#search-results ul.search li').length > 0",
            timeout=1e3 * SEARCH,
        )
        hits = tab.eval_on_selector_all(
            "#search-results ul.search li a", "links => links.map(a => a.href)"
        )
        _settle(tab, pending)  # the summaries' fetches, over http
    finally:
        context.close()
    assert not errors, errors
    assert any("notebooks/01_quadcopter_model.html" in h for h in hits), hits
    assert any("api/quadlab.integrators.html" in h for h in hits), hits


def test_a_notebook_links_the_names_it_mentions_to_the_api(built: Path):
    page = (built / "notebooks" / "05_closed_loop_simulation.html").read_text(encoding="utf-8")
    assert 'href="../api/quadlab.simulate.html#quadlab.simulate.closed_loop"' in page


# The notebook cell just before the site's note: the panel, as it was saved.
_PANEL = """() => {
    const note = [...document.querySelectorAll('.admonition.note')]
        .find(n => n.textContent.includes('needs a running kernel'));
    const cell = note && note.previousElementSibling;
    if (!cell || !cell.classList.contains('cell')) return null;
    return {
        code: cell.querySelector('.cell_input').textContent,
        figures: [...cell.querySelectorAll('.cell_output img')]
            .filter(img => img.complete && img.naturalWidth > 0).length,
        text: cell.querySelector('.cell_output').textContent,
        note: note.textContent,
    };
}"""


def test_notebook_06_shows_the_stored_panel_and_says_it_needs_a_kernel(
    built: Path, server: str, browser
):
    context = browser.new_context()
    try:
        tab = context.new_page()
        tab.goto(f"{server}notebooks/06_tuning_with_widgets.html", wait_until="load")
        panel = tab.evaluate(_PANEL)
    finally:
        context.close()
    assert panel is not None, "a note right after the panel's cell"
    assert "tuning_panel(" in panel["code"]
    assert panel["figures"] >= 2, "the flight and the thrusts, as the panel last drew them"
    assert "Q velocity" in panel["text"], "the panel's controls, as they were saved"
    assert "JupyterLab" in panel["note"]
    page = (built / "notebooks" / "06_tuning_with_widgets.html").read_text(encoding="utf-8")
    assert "jupyter-widgets" not in page and "require.js" not in page, "no widget manager"


def test_out_pointing_at_a_file_is_a_value_error(tmp_path: Path):
    file = tmp_path / "not-a-folder"
    file.write_text("x")
    with pytest.raises(ValueError, match="folder"):
        quadlab_site.build_site(file)
    folder = tmp_path / "busy"
    folder.mkdir()
    (folder / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match="empty folder"):
        quadlab_site.build_site(folder)
    assert (folder / "notes.txt").read_text() == "mine"
    with pytest.raises(ValueError, match="jobs"):
        quadlab_site.build_site(tmp_path / "new", jobs=0)


def test_importing_quadlab_site_needs_no_sphinx():
    code = "import sys, quadlab, quadlab.site; print('sphinx' in sys.modules)"
    answer = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            check=True, timeout=120)
    assert answer.stdout.strip() == "False", answer.stderr
