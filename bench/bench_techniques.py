"""Device time of every screen-space technique's stages against SSAO-32, side by side.

Each technique runs as its packaged graph chains it (AO node, then its packaged denoiser):
SSAO-32 + bilateral x/y, HBAO + HBAO+ blur x/y, GTAO + XeGTAO denoise, VBAO + XeGTAO
denoise, each at its presets. The G-buffer (demo scene by default) is rendered once; each
chain is timed by its kernels' profiling events; the chains run round-robin (one warm-up
round, then --runs rounds) so load on the machine hits them alike, and the table gives the
medians and the ratios to SSAO-32 (AO node alone, and AO + denoiser).

    python bench/bench_techniques.py [--scene demo] [--size 1280x720] [--runs 5]
        [--device cpu] [--radius 0.5] [--only gtao-high,ssao-32] [--json FILE]

`--size 1920x1080 --only gtao-high,ssao-32 --device gpu` is the GPU target's command.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from slicebench import chains, gbuffer, median, run_chain  # noqa: E402

from clao.device import get_device  # noqa: E402


def taps(label):
    from clao.stages import gtao, hbao, vbao
    name, _, q = label.partition("-")
    q = q.removesuffix("-cut")
    if name == "ssao":
        return 32
    if name == "hbao":
        return hbao.HBAO.taps_per_pixel(*hbao.PRESETS[q])
    presets = vbao.PRESETS if name == "vbao" else gtao.PRESETS
    return gtao.GTAO.taps_per_pixel(*presets[q])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scene", default="demo")
    ap.add_argument("--size", default="1280x720")
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--radius", type=float, default=0.5)
    ap.add_argument("--only", default="")
    ap.add_argument("--json", default="")
    a = ap.parse_args(argv)
    size = tuple(int(x) for x in a.size.lower().split("x"))
    dev = get_device(a.device)
    _, view, gb = gbuffer(a.scene, size, dev)
    todo = [c for c in chains() if not a.only or c[0] in a.only.split(",")]
    times = {c[0]: [] for c in todo}
    for r in range(a.runs + 1):
        for c in todo:
            _, _, t = run_chain(c, gb, view, dev, a.radius)
            if r:                         # round 0 warms up (kernel builds)
                times[c[0]].append(t)
    rows = []
    for c in todo:
        per_stage = {k: median([t[k] for t in times[c[0]]]) for k in times[c[0]][0]}
        ao_ms = per_stage[c[1]]
        rows.append({"chain": c[0], "taps_per_pixel": taps(c[0]), "ao_ms": ao_ms,
                     "denoise_ms": sum(v for k, v in per_stage.items() if k != c[1]),
                     "stages_ms": per_stage})
    base = next((r for r in rows if r["chain"] == "ssao-32"), None)
    print(f"device: {dev.describe()}; scene {a.scene} at {a.size}, radius {a.radius}, "
          f"median of {a.runs} runs (round-robin)")
    print(f"{'chain':<12} {'taps':>5} {'AO ms':>9} {'denoise ms':>11} {'total ms':>9} "
          f"{'AO/ssao':>8} {'total/ssao':>10}")
    for r in rows:
        tot = r["ao_ms"] + r["denoise_ms"]
        ra = r["ao_ms"] / base["ao_ms"] if base else float("nan")
        rt = tot / (base["ao_ms"] + base["denoise_ms"]) if base else float("nan")
        r["ratio_ao"], r["ratio_total"] = ra, rt
        print(f"{r['chain']:<12} {r['taps_per_pixel']:>5} {r['ao_ms']:>9.2f} "
              f"{r['denoise_ms']:>11.2f} {tot:>9.2f} {ra:>8.2f} {rt:>10.2f}")
    if a.json:
        Path(a.json).write_text(json.dumps({"device": dev.info(), "size": a.size,
                                            "scene": a.scene, "rows": rows}, indent=1))
    return rows


if __name__ == "__main__":
    main()
