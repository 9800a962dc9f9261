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
        # every legend entry names its graph, its stage and its device, and no two read
        # the same
        legend = driver.execute_script(
            "return [...document.querySelectorAll('#scaling .legendtext')]"
            ".map(t => t.textContent);")
        assert len(legend) == len(set(legend)) == len(
            {(r["graph"], r["node"], r["device"], r["driver"]) for r in rows})
        for r in rows:
            assert any(t.startswith(f"{r['graph']} · {r['node']}") and r["device"] in t
                       for t in legend), (r["graph"], r["node"], legend)
        # the median's interval is drawn: the first trace has error bars
        bars = driver.execute_script(
            "const d = document.getElementById('scaling').data[0];"
            "return d.error_y && d.error_y.array;")
        assert bars and all(b >= 0 for b in bars)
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
        links = [c[0] for c in driver.execute_script(
            "return document.getElementById('pareto').data[0].customdata;")]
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


# ---- a sweep page a reader decides from ---------------------------------------------------
TWO_VIEWS = """cameras:
  - {position: [2.0, 1.5, 3.0], look_at: [0, 0.4, 0], fov_y: 50}
  - {position: [-2.5, 1.0, 2.0], look_at: [0, 0.4, 0], fov_y: 60}
image: {width: 48, height: 27}
objects:
  - {primitive: plane, size: [6, 6]}
  - {primitive: box, extents: [0.8, 0.8, 0.8], transform: {translate: [0, 0.4, 0]}}
  - {primitive: sphere, radius: 0.3, subdivisions: 2, transform: {translate: [0.8, 0.3, 0.3]}}
"""


@pytest.fixture(scope="module")
def decision_dir(tmp_path_factory) -> Path:
    """Two techniques, three settings, two views: a front, budgets and a grid to read."""
    out = tmp_path_factory.mktemp("decide")
    scene = out.parent / "two_views.yaml"
    scene.write_text(TWO_VIEWS)
    old = os.environ.get("CLAO_CACHE")
    os.environ["CLAO_CACHE"] = str(tmp_path_factory.mktemp("cache"))
    try:
        assert main(["sweep", str(scene), "--graph", "ssao", "--graph", "sao",
                     "--grid", "ssao.samples=2,8", "--grid", "sao.samples=4",
                     "--reference-samples", "16", "--workers", "0", "--out", str(out),
                     "--no-progress"]) == 0
    finally:
        if old is None:
            os.environ.pop("CLAO_CACHE", None)
        else:
            os.environ["CLAO_CACHE"] = old
    return out


def _png_front(path: Path) -> dict:
    from PIL import Image
    from clao.evidence.plots import FRONT_KEY
    with Image.open(path) as img:
        return json.loads(img.text[FRONT_KEY])


def _plot_traces(driver, role: str) -> list[dict]:
    return driver.execute_script(
        "return document.getElementById('pareto').data.map((d, i) => ({i: i, meta: d.meta, "
        "n: (d.x || []).length})).filter(d => d.meta && d.meta.role === arguments[0]);", role)


@pytest.mark.parametrize("metric", ["mae", "ssim"])
def test_sweep_page_reads_as_one_decision(decision_dir, tmp_path, metric):
    """Whichever plot a reader looks at, the same front: the interactive plot's and the
    embedded PNG's; every point names its technique; the budget list's picks lie on that
    front; the table's last column can be brought into view with its key columns still in
    sight; the image grid shows the reference and each technique's winner."""
    page = build_report(decision_dir, metric=metric)
    rows = json.loads((decision_dir / "sweep.json").read_text())["rows"]
    techniques = sorted({r["technique"] for r in rows})
    driver = require_browser()
    try:
        _open(driver, page)
        assert console_errors(driver) == []
        assert _images_decoded(driver) == []
        driver.save_screenshot(str(_screenshot_dir(tmp_path) / f"report_decide_{metric}.png"))
        label = {"mae": "MAE", "ssim": "SSIM"}[metric]
        assert f"ranks by {label}" in driver.find_element("css selector", "p.meta").text
        # the same front in the interactive plot and in the PNG the page shows
        (front,) = _plot_traces(driver, "front")
        png_name = driver.find_element(
            "xpath", "//figure/a[starts-with(@href, 'pareto')]").get_attribute("href")
        png = _png_front(decision_dir / Path(png_name).name)
        assert png["metric"] == metric
        assert [f["key"] for f in png["panels"][0]["front"]] == front["meta"]["keys"]
        assert [f["tied_with"] for f in png["panels"][0]["front"]] == front["meta"]["tied_with"]
        assert front["n"] >= 1
        # every point names its technique, in its hover and in the legend
        legend = driver.execute_script(
            "return [...document.querySelectorAll('#pareto .legendtext')]"
            ".map(t => t.textContent);")
        assert set(techniques) <= set(legend)
        named = set()
        for trace in _plot_traces(driver, "settings"):
            for k in range(trace["n"]):
                text = _hover_text(driver, "pareto", trace["i"], k)
                assert trace["meta"]["technique"] in text, text
                named.add(trace["meta"]["technique"])
        assert named == set(techniques)
        for f in png["panels"][0]["front"]:
            assert f["key"].split(" · ")[0] in techniques
        # the budget list recommends settings on that front
        picks = [td.text for td in driver.find_elements("css selector", "table.budgets td.overall")]
        assert picks and all(any(k in p for k in front["meta"]["keys"]) or "no setting fits" in p
                             for p in picks), picks
        # the table fits: its box stays in the page, and scrolled to the end its last column
        # is in view with technique and setting still beside it
        geo = driver.execute_script("""
            const t = document.getElementById('sweep-table'), box = t.parentElement;
            box.scrollLeft = box.scrollWidth;
            const ths = t.tHead.rows[0].cells, b = box.getBoundingClientRect();
            const last = ths[ths.length - 1].getBoundingClientRect();
            const first = ths[0].getBoundingClientRect(), second = ths[1].getBoundingClientRect();
            return {box: [b.left, b.right], last: [last.left, last.right],
                    first: [first.left, first.right], second: [second.left, second.right],
                    page: document.documentElement.clientWidth,
                    lastText: ths[ths.length - 1].textContent};""")
        assert geo["box"][1] <= geo["page"] + 1
        assert geo["box"][0] - 1 <= geo["last"][0] and geo["last"][1] <= geo["box"][1] + 1
        assert abs(geo["first"][0] - geo["box"][0]) < 3 and geo["second"][0] >= geo["first"][1] - 1
        assert geo["lastText"].startswith("images")
        # the image grid: the reference and one winner per technique, drawn
        cols = driver.find_elements("css selector",
                                    "#image-grid .grid-budget:not([hidden]) figure.gridcol")
        assert [c.get_attribute("data-technique") for c in cols] == ["reference"] + techniques
        for c in cols:
            first_img = c.find_elements("css selector", "img")[0]
            # drawn, not blank: on this open scene an accurate AO image is mostly 1s (SSAO
            # without false occlusion: 3.7 % of its pixels differ from the commonest)
            drawn = non_blank_fraction(element_pixels(first_img))
            assert drawn > 0.01, (c.get_attribute("data-technique"), drawn)
        assert len(cols[1].find_elements("css selector", "img")) == 3   # AO, error, FLIP
        options = driver.find_elements("css selector", "#grid-budget option")
        if len(options) > 1:
            chosen = driver.find_element("css selector", "#grid-budget").get_attribute("value")
            other = next(o for o in options if o.get_attribute("value") != chosen)
            other.click()
            visible = driver.find_elements("css selector", "#image-grid .grid-budget:not([hidden])")
            assert [v.get_attribute("data-budget") for v in visible] == \
                [other.get_attribute("value")]
    finally:
        driver.quit()


def test_a_budget_no_trial_meets(decision_dir, tmp_path, capsys):
    page = build_report(decision_dir, budgets=[0.0001, 1000.0])
    rows = json.loads((decision_dir / "sweep.json").read_text())["rows"]
    from clao.evidence.front import analyse
    fastest = min(analyse(rows, "mae").panels[0].entries, key=lambda e: e.time_ms)
    driver = require_browser()
    try:
        _open(driver, page)
        assert console_errors(driver) == []
        cells = {tr.get_attribute("data-budget"): tr.find_element("css selector", "td.overall").text
                 for tr in driver.find_elements("css selector", "table.budgets tbody tr")}
        assert set(cells) == {"0.0001", "1000"}
        assert cells["0.0001"].startswith("no setting fits 0.0001 ms (fastest: "
                                          f"{fastest.key} at ")
        assert "no setting fits" not in cells["1000"]
        # no technique meets 0.0001 ms, so the grid offers only 1000 ms
        options = [o.get_attribute("value") for o in
                   driver.find_elements("css selector", "#grid-budget option")]
        assert options == ["1000"]
    finally:
        driver.quit()
    assert main(["report", str(decision_dir), "--budgets", "soon"]) == 2
    err = capsys.readouterr().err
    assert "--budgets" in err and err.count("\n") == 1
    assert main(["report", str(decision_dir), "--metric", "psnr2"]) == 2
    assert "psnr" in capsys.readouterr().err
    # a sweep from before FLIP has no flip column to rank by: said so, nothing written
    old = decision_dir.parent / "old_sweep"
    shutil.copytree(decision_dir, old)
    doc = json.loads((old / "sweep.json").read_text())
    for r in doc["rows"]:
        r.pop("flip")
    (old / "sweep.json").write_text(json.dumps(doc))
    (old / "report.html").unlink()
    assert main(["report", str(old), "--metric", "flip"]) == 2
    err = capsys.readouterr().err
    assert "no row has 'flip'" in err and err.count("\n") == 1
    assert not (old / "report.html").exists()


def _inject_timing(monkeypatch, ms_of):
    """Every timed render of a sweep reports `ms_of(overrides)` ms after the G-buffer, in
    place of what the device measured (None: the measurement stands)."""
    import clao.rendering
    real = clao.rendering.render

    def render(scene, graph, **kw):
        result = real(scene, graph, **kw)
        ms = ms_of(kw.get("overrides") or {})
        if ms is not None:
            after = [s for s in result.report["stages"] if s["node"] != "gbuffer"]
            for s in after:
                s["device_ms"] = ms / len(after)
        return result
    monkeypatch.setattr(clao.rendering, "render", render)


@pytest.mark.parametrize("noisy", [False, True])
def test_noisy_setting_is_shown_tied_not_ranked(tmp_path, monkeypatch, noisy):
    """Two settings with the same AO (the shading's ambient does not touch it), one of them
    slower: steady, the page ranks the faster first and leaves the slower off the front;
    with the slower one's runs noisy around the same time, the page shows them tied."""
    import random
    monkeypatch.setenv("CLAO_CACHE", str(tmp_path / "cache"))
    rng = random.Random(0)

    def ms_of(overrides):
        amb = overrides.get("shade.ambient")
        if amb is None:
            return None
        if amb == 0.3:
            return 0.6 * (1 + 0.001 * rng.random())
        return 0.6 * rng.lognormvariate(0, 0.6) if noisy else 0.9 * (1 + 0.001 * rng.random())
    _inject_timing(monkeypatch, ms_of)
    out = tmp_path / "sw"
    assert main(["sweep", "demo", "--graph", "ssao", "--grid", "shade.ambient=0.3,0.5",
                 "--size", "32x18", "--reference-samples", "8", "--workers", "0",
                 "--budgets", "1,2", "--out", str(out), "--no-progress"]) == 0
    rows = {r["params"]["shade.ambient"]: r for r in clao_rows(out)}
    assert rows[0.3]["mae"] == rows[0.5]["mae"]
    assert rows[0.5]["time_noisy"] == noisy and not rows[0.3]["time_noisy"]
    page = build_report(out)
    fast, slow = "ssao · ambient=0.3", "ssao · ambient=0.5"
    driver = require_browser()
    try:
        _open(driver, page)
        assert console_errors(driver) == []
        driver.save_screenshot(str(_screenshot_dir(tmp_path) / f"report_noisy_{noisy}.png"))
        cell = driver.find_element(
            "css selector", 'table.budgets tr[data-budget="1"] td.overall').text
        (front,) = _plot_traces(driver, "front")
        # the front table's "tied with" column (the sixth)
        front_rows = {tr.find_elements("css selector", "td")[1].text + " · " +
                      tr.find_elements("css selector", "td")[2].text:
                      tr.find_elements("css selector", "td")[5].text
                      for tr in driver.find_elements("css selector", "#front-1 tbody tr")}
        if noisy:
            assert cell.startswith("tied:") and fast in cell and slow in cell, cell
            assert sorted(front["meta"]["keys"]) == [fast, slow]
            assert front["meta"]["tied_with"] in ([[slow], [fast]], [[fast], [slow]])
            assert front_rows == {fast: slow, slow: fast}
        else:
            assert "tied" not in cell and cell.startswith(fast) and slow not in cell, cell
            assert front["meta"]["keys"] == [fast]
            assert front["meta"]["tied_with"] == [[]] and front_rows == {fast: "—"}
    finally:
        driver.quit()


def clao_rows(out: Path) -> list[dict]:
    return json.loads((out / "sweep.json").read_text())["rows"]
