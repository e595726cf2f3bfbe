"""The headless Chromium of the browser tests (test_browser.py, test_site.py).

Debian's ``chromium`` is driven by Playwright; Playwright's own browser download is not used.
``QUADLAB_CHROMIUM`` names another binary. Playwright is imported on first launch, so that a
test module can skip, with its own reason, when the package is missing.
"""

from __future__ import annotations

import contextlib
import os
import shutil
from collections.abc import Iterator, Sequence
from typing import TYPE_CHECKING

import pytest

if TYPE_CHECKING:
    from playwright.sync_api import Browser

CHROMIUM = os.environ.get("QUADLAB_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
"""The Chromium binary."""

CHROMIUM_ARGS: tuple[str, ...] = (
    "--headless",
    "--no-sandbox",  # CI runs as root, where Chromium's sandbox refuses to start
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    # No traffic of the browser's own: the pages under test, served on this machine, are the
    # only source of requests (the machine may have no network).
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)
"""The arguments of every launch; a test module adds its own after them."""


def skip_without_chromium(*, allow_module_level: bool = False) -> None:
    """Skip the test (or, with ``allow_module_level``, the module) when :data:`CHROMIUM` is not
    an executable file."""
    if not os.access(CHROMIUM, os.X_OK):
        pytest.skip(
            f"no Chromium binary at {CHROMIUM} (apt-get install chromium, or set QUADLAB_CHROMIUM)",
            allow_module_level=allow_module_level,
        )


@contextlib.contextmanager
def launch_chromium(extra_args: Sequence[str] = ()) -> Iterator[Browser]:
    """Headless :data:`CHROMIUM` through Playwright, closed on leaving the block.

    Parameters
    ----------
    extra_args : sequence of str
        Command-line switches after :data:`CHROMIUM_ARGS`.

    Yields
    ------
    playwright.sync_api.Browser
    """
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM,
                                     args=[*CHROMIUM_ARGS, *extra_args])
        try:
            yield browser
        finally:
            browser.close()
