"""How fast a sweep's report opens, and how big it is (the targets: a 50-row sweep's
report drawn in headless Chromium in under 2 s from navigation start, under 20 MB).

    python bench/bench_report.py [--size 320x180] [--runs 5] [--out DIR]

Runs a real 50-row sweep of the demo (ssao.samples × blur_x.radius, 5 × 10, in-process,
16-spp reference), writes its report, then opens it `--runs` times in a fresh headless
Chromium each time and prints the median time from navigation start to every plot drawn
(each plotly div has its SVG) and every image decoded, with the HTML's size.
"""
from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE.parent / "tests"))

from browser import start_browser  # noqa: E402

from clao.cli import main as clao_main  # noqa: E402
from clao.evidence.report import build_report  # noqa: E402

DRAWN = """
const done = arguments[arguments.length - 1];
(function wait(){
  const plots = [...document.querySelectorAll('.js-plotly-plot')];
  const imgs = [...document.images];
  if (plots.length && plots.every(p => p.querySelector('.main-svg')) &&
      imgs.every(i => i.complete && i.naturalWidth > 0)) done(performance.now());
  else setTimeout(wait, 5);
})();"""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", default="320x180")
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--out", default=None)
    a = ap.parse_args()
    out = Path(a.out or tempfile.mkdtemp(prefix="clao-report-bench-"))
    os.environ.setdefault("CLAO_CACHE", str(out / "cache"))
    if not (out / "sweep.json").is_file():
        code = clao_main(["sweep", "demo", "--graph", "ssao",
                          "--grid", "ssao.samples=4,8,16,32,64",
                          "--grid", "blur_x.radius=0,1,2,3,4,5,6,7,8,9",
                          "--size", a.size, "--reference-samples", "16", "--workers", "0",
                          "--runs", "1", "--out", str(out), "--no-progress"])
        if code:
            return code
    t0 = time.perf_counter()
    page = build_report(out)
    build_s = time.perf_counter() - t0
    size_mb = page.stat().st_size / 1e6
    times = []
    for _ in range(a.runs):
        driver, why = start_browser()
        if driver is None:
            print(f"no browser: {why}")
            return 3
        try:
            driver.set_script_timeout(30)
            driver.get(page.resolve().as_uri())
            times.append(driver.execute_async_script(DRAWN) / 1e3)
        finally:
            driver.quit()
    rows = len(__import__("json").loads((out / "sweep.json").read_text())["rows"])
    print(f"CPU: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs")
    print(f"sweep: {rows} rows at {a.size} in {out}")
    print(f"report.html: {size_mb:.2f} MB (target < 20 MB), built in {build_s:.2f} s")
    print(f"navigation start → every plot drawn and image decoded: median "
          f"{statistics.median(times):.2f} s over {len(times)} fresh browsers "
          f"(min {min(times):.2f}, max {max(times):.2f}; target < 2 s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
