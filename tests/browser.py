"""Headless Chromium for the report tests, driven through the DevTools protocol by Selenium.

`browser()` yields a driver, or skips with the reason when no Chromium/ChromeDriver is
installed, except under `CI=true`, where a missing browser is a failure (CI installs Debian's
`chromium` and `chromium-driver`).
"""
from __future__ import annotations

import io
import os
import shutil

import numpy as np
import pytest

CHROMIUM_FLAGS = ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic",
                  "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--window-size=1400,1800"]


def _find(*names: str) -> str | None:
    for n in names:
        path = shutil.which(n)
        if path:
            return path
    return None


def start_browser():
    """A Selenium Chrome driver on Debian's chromium, or None with the reason."""
    chromium = _find("chromium", "chromium-browser", "google-chrome")
    driver_path = _find("chromedriver")
    if chromium is None or driver_path is None:
        return None, "no headless browser: install Debian's chromium and chromium-driver"
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
    except ImportError:
        return None, "selenium is not installed (pip install -e '.[test]')"
    opts = webdriver.ChromeOptions()
    opts.binary_location = chromium
    for flag in CHROMIUM_FLAGS:
        opts.add_argument(flag)
    opts.add_argument(f"--user-data-dir={os.environ.get('TMPDIR', '/tmp')}/clao-chromium-"
                      f"{os.getpid()}")
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    return webdriver.Chrome(service=Service(driver_path), options=opts), ""


def require_browser():
    driver, why = start_browser()
    if driver is None:
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"CI=true but {why}")
        pytest.skip(why)
    return driver


def console_errors(driver) -> list[dict]:
    return [e for e in driver.get_log("browser") if e.get("level") == "SEVERE"]


def element_pixels(element) -> np.ndarray:
    """The element's screenshot as an RGB array."""
    import imageio.v3 as iio
    return iio.imread(io.BytesIO(element.screenshot_as_png))[..., :3]


def non_blank_fraction(pixels: np.ndarray) -> float:
    """Share of pixels that differ from the element's most common (background) colour."""
    flat = pixels.reshape(-1, pixels.shape[-1]).astype(np.int32)
    colours, counts = np.unique(flat, axis=0, return_counts=True)
    background = colours[np.argmax(counts)]
    return float(np.mean(np.any(np.abs(flat - background) > 8, axis=1)))
