"""`clao report`: the HTML page of a render, bench or sweep folder, opened in headless
Chromium. Each browser test asserts no console errors, plots drawn with non-blank pixels,
images decoded, and (where there is a plot to hover) the hover text holding the right values.
Screenshots go to `$CLAO_SCREENSHOT_DIR` when it is set, else to the test's tmp folder."""
from __future__ import annotations

import json
import os
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from browser import console_errors, element_pixels, non_blank_fraction, require_browser
from clao.cli import main
from clao.evidence.report import build_report, pareto_front

SIZE = "96x54"


def _screenshot_dir(tmp_path: Path) -> Path:
    d = Path(os.environ.get("CLAO_SCREENSHOT_DIR") or tmp_path)
    d.mkdir(parents=True, exist_ok=True)
    return d


@pytest.fixture(scope="module")
def render_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("render")
    assert main(["render", "--size", SIZE, "--out", str(out), "--output", "ao_raw",
                 "--output", "ao", "--output", "image", "--output", "image_no_ao",
                 "--output", "gbuffer.mask", "--set", "ssao.radius=0.5"]) == 0
    ref = tmp_path_factory.mktemp("reference")
    assert main(["render", "--graph", "rtao", "--size", SIZE, "--out", str(ref),
                 "--set", "rtao.samples=16", "--set", "rtao.max_distance=0.5"]) == 0
    shutil.copy(ref / "ao.npy", out / "reference.npy")
    return out


@pytest.fixture(scope="module")
def bench_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("bench")
    assert main(["bench", "demo", "--size", "64x36", "--size", "96x54", "--runs", "1",
                 "--out", str(out)]) == 0
    return out


def _open(driver, page: Path):
    driver.get(page.resolve().as_uri())
    driver.set_script_timeout(20)
    # every plotly div drawn (it has its SVG) before anything is measured
    driver.execute_async_script("""
        const done = arguments[arguments.length - 1];
        const t0 = Date.now();
        (function wait(){
          const plots = [...document.querySelectorAll('.js-plotly-plot')];
          if (plots.length && plots.every(p => p.querySelector('.main-svg'))) done(true);
          else if (Date.now() - t0 > 15000) done(false); else setTimeout(wait, 50);
        })();""")


def _images_decoded(driver) -> list[str]:
    """The alt texts of <img> elements that did not decode."""
    return driver.execute_script(
        "return [...document.images].filter(i => !(i.complete && i.naturalWidth > 0))"
        ".map(i => i.alt);")


def _hover_text(driver, div_id: str, curve: int, point: int) -> str:
    return driver.execute_script(f"""
        const gd = document.getElementById('{div_id}');
        Plotly.Fx.unhover(gd);
        const sub = (gd.data[{curve}].xaxis || 'x') + (gd.data[{curve}].yaxis || 'y');
        Plotly.Fx.hover(gd, [{{curveNumber: {curve}, pointNumber: {point}}}], sub);
        return [...gd.querySelectorAll('.hoverlayer text')].map(t => t.textContent).join(' | ');
    """)


def test_render_report_in_browser(render_dir, tmp_path):
    page = build_report(render_dir)
    assert page == render_dir / "report.html"
    assert (render_dir / "ao_error.png").is_file()        # signed error map written
    driver = require_browser()
    try:
        _open(driver, page)
        assert console_errors(driver) == []
        assert _images_decoded(driver) == []
        shots = _screenshot_dir(tmp_path)
        driver.save_screenshot(str(shots / "report_render.png"))
        timing = driver.find_element("id", "timing")
        assert non_blank_fraction(element_pixels(timing)) > 0.02
        for alt in ("with AO", "AO, denoised", "flip comparison"):
            img = driver.find_element("css selector", f'img[alt="{alt}"]')
            assert non_blank_fraction(element_pixels(img)) > 0.05, alt
        hover = _hover_text(driver, "timing", 0, 0)
        first_device_stage = next(s for s in json.loads(
            (render_dir / "report.json").read_text())["stages"] if s["device_ms"] is not None)
        assert first_device_stage["stage"] in hover
        # the flip comparison swaps to the reference on click
        flip = driver.find_element("id", "flip-ref")
        before = flip.get_attribute("src")
        flip.click()
        assert flip.get_attribute("src") != before
        assert driver.find_element("id", "flip-ref-label").text == "reference"
    finally:
        driver.quit()


def test_bench_report_in_browser(bench_dir, tmp_path):
    page = build_report(bench_dir)
    rows = json.loads((bench_dir / "bench.json").read_text())
    rows = rows.get("rows", rows) if isinstance(rows, dict) else rows
    driver = require_browser()
    try:
        _open(driver, page)
        assert console_errors(driver) == []
        driver.save_screenshot(str(_screenshot_dir(tmp_path) / "report_bench.png"))
        plot = driver.find_element("id", "scaling")
        assert non_blank_fraction(element_pixels(plot)) > 0.02
        # the first trace's first point: the smallest size of the first series
        hover = _hover_text(driver, "scaling", 0, 0)
        assert "64×36" in hover or "64x36" in hover, hover
        table_rows = driver.find_elements("css selector", "#bench-table tbody tr")
        assert len(table_rows) == len(rows)
    finally:
        driver.quit()


def test_report_of_a_folder_without_results_is_a_user_error(tmp_path, capsys):
    assert main(["report", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "report.json" in err and "fix:" in err and "Traceback" not in err
    assert main(["report", str(tmp_path / "missing")]) == 2
    assert not (tmp_path / "report.html").exists()


def test_pareto_front_keeps_only_undominated_points():
    pts = [(1.0, 0.5), (2.0, 0.3), (1.5, 0.6), (3.0, 0.3), (0.5, 0.9), (4.0, 0.1)]
    assert pareto_front(pts) == [4, 0, 1, 5]
    assert pareto_front([]) == []
    # ties in time keep the lower error only
    assert pareto_front([(1.0, 0.2), (1.0, 0.1)]) == [1]


def test_report_html_is_self_contained(render_dir):
    text = build_report(render_dir).read_text()
    # no network: no external scripts, stylesheets or images
    assert '<script src="http' not in text and '<link rel="stylesheet" href="http' not in text
    assert 'src="http' not in text
    # thumbnails inlined, full-size files linked relatively
    assert 'src="data:image/png;base64,' in text and 'href="ao.png"' in text
    assert str(render_dir) not in text.replace(str(render_dir / "report.json"), "")


@pytest.fixture(scope="module")
def sweep_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("sweep")
    cache = tmp_path_factory.mktemp("cache")
    old = os.environ.get("CLAO_CACHE")
    os.environ["CLAO_CACHE"] = str(cache)
    try:
        assert main(["sweep", "demo", "--graph", "ssao", "--grid", "ssao.samples=4,8,16",
                     "--size", "64x36", "--reference-samples", "16", "--workers", "0",
                     "--runs", "1", "--out", str(out), "--no-progress"]) == 0
    finally:
        if old is None:
            os.environ.pop("CLAO_CACHE", None)
        else:
            os.environ["CLAO_CACHE"] = old
    return out


def test_sweep_report_in_browser(sweep_dir, tmp_path):
    page = build_report(sweep_dir)
    data = json.loads((sweep_dir / "sweep.json").read_text())
    rows = data["rows"] if isinstance(data, dict) else data
    driver = require_browser()
    try:
        _open(driver, page)
        assert console_errors(driver) == []
        assert _images_decoded(driver) == []
        driver.save_screenshot(str(_screenshot_dir(tmp_path) / "report_sweep.png"))
        plot = driver.find_element("id", "pareto")
        assert non_blank_fraction(element_pixels(plot)) > 0.02
        # hover the points of the first series: each names its own parameter value
        trace = driver.execute_script(
            "const d = document.getElementById('pareto').data[0];"
            "return {x: d.x, y: d.y, n: d.x.length};")
        seen = set()
        for i in range(trace["n"]):
            text = _hover_text(driver, "pareto", 0, i)
            assert "ssao.samples = " in text, text
            seen.add(re.search(r"ssao\.samples = (\d+)", text).group(1))
        assert seen == {"4", "8", "16"}
        # each point opens its own images: the AO and the signed error beside the sweep
        links = driver.execute_script("return document.getElementById('pareto').data[0]"
                                      ".customdata;")
        assert len(set(links)) == trace["n"]
        for link in links:
            assert (sweep_dir / link).is_file(), link
        for row in rows:
            assert (sweep_dir / row["images"]["ao"]).is_file()
            assert (sweep_dir / row["images"]["error"]).is_file()
        assert len(driver.find_elements("css selector", "#sweep-table tbody tr")) == len(rows)
        # sorting the table by a numeric column orders it
        header = driver.find_element("xpath", "//table[@id='sweep-table']//th[.='mae']")
        header.click()
        col = [th.text for th in driver.find_elements("css selector", "#sweep-table th")
               ].index("mae")
        values = [float(tr.find_elements("css selector", "td")[col].get_attribute("data-v"))
                  for tr in driver.find_elements("css selector", "#sweep-table tbody tr")]
        assert values == sorted(values)
    finally:
        driver.quit()


def test_tune_report_in_browser(tmp_path, monkeypatch):
    monkeypatch.setenv("CLAO_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "tune"
    assert main(["tune", "ssao", "--size", "48x27", "--reference-samples", "16", "--runs", "1",
                 "--budget-ms", "20", "--trials", "3", "--out", str(out),
                 "--no-progress"]) == 0
    page = build_report(out)
    trials = list(__import__("csv").DictReader((out / "trials.csv").open()))
    driver = require_browser()
    try:
        _open(driver, page)
        assert console_errors(driver) == []
        driver.save_screenshot(str(_screenshot_dir(tmp_path) / "report_tune.png"))
        plot = driver.find_element("id", "trials")
        assert non_blank_fraction(element_pixels(plot)) > 0.02
        # the first trace holds the settings that met the budget when re-measured
        text = _hover_text(driver, "trials", 0, 0)
        first = next(t for t in trials if t["mae"] and t["met_budget"] == "1")
        assert f"trial {first['trial']}" in text and "ssao.samples = " in text
        assert re.search(rf"ssao\.samples = {first['ssao.samples']}(?!\d)", text), text
    finally:
        driver.quit()
