"""Fixtures the controller tests share: a headless Chromium for the desk's end-to-end tests."""

import shutil

import pytest

CHROMIUM_FLAGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--no-first-run"]


# --- the browser ---------------------------------------------------------------------------------
def _find_chromium() -> tuple[str | None, str]:
    """Path of a chromium on PATH, else (None, why). The suite installs nothing: `make browser` (which
    `make test` runs first) installs Debian's chromium where it can."""
    for name in ("chromium", "chromium-browser"):
        path = shutil.which(name)
        if path:
            return path, ""
    return None, "no chromium on PATH (`make browser` installs Debian's chromium as root, or install one yourself)"


@pytest.fixture(scope="module")
def browser():
    path, why = _find_chromium()
    if path is None:
        pytest.skip(f"no browser for the desk's end-to-end tests: {why}")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=path, headless=True, args=CHROMIUM_FLAGS)
        yield b
        b.close()
