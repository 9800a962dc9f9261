"""Build options against device time, and what the compiler made of each kernel.

For each set of extra OpenCL build options (appended to what clao passes), every chosen
stage runs on one G-buffer (demo scene by default) round-robin, timed by its profiling
events (median of --runs after a warm-up round), with the largest difference of its output
from the first option set's. Then each program's device binary (PTX text on NVIDIA's
OpenCL) and build log (`-cl-nv-verbose`: registers, spills) are written under --dump, so
instruction mixes can be read per kernel.

    python bench/gpu_kernel_variants.py --device gpu --size 1920x1080 --runs 30 \
        --dump out/ptx [--options="none;-cl-mad-enable;..."]

Options that change results (`-cl-fast-relaxed-math` assumes no infinities, which the
G-buffer's background uses) are measured to bound what the arithmetic costs, not to ship.
"""
from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from slicebench import gbuffer  # noqa: E402

from clao.device import get_device  # noqa: E402
from clao.stages import run_stage  # noqa: E402

STAGES = {   # label: (stage, params, inputs)
    "ssao-32": ("ao.ssao", {"samples": 32, "radius": 0.5}, "g"),
    "gtao-3x3": ("ao.gtao", {"slices": 3, "steps": 3, "radius": 0.5}, "g"),
    "hbao-2x2": ("ao.hbao", {"directions": 2, "steps": 2, "radius": 0.5}, "g"),
    "vbao-2x2": ("ao.vbao", {"slices": 2, "steps": 2, "radius": 0.5}, "g"),
    "bilateral-x": ("filter.bilateral", {"axis": "x", "radius": 4, "sigma": 2.0,
                                         "depth_threshold": 0.05}, "f"),
    "denoise": ("filter.xegtao_denoise", {}, "f"),
    "hbao-blur-x": ("filter.hbao_blur", {"axis": "x"}, "f"),
}
DEFAULT_OPTIONS = ["none", "-cl-mad-enable", "-cl-denorms-are-zero",
                   "-cl-mad-enable -cl-denorms-are-zero -cl-no-signed-zeros",
                   "-cl-unsafe-math-optimizations", "-cl-fast-relaxed-math"]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scene", default="demo")
    ap.add_argument("--size", default="1920x1080")
    ap.add_argument("--runs", type=int, default=30)
    ap.add_argument("--device", default="gpu")
    ap.add_argument("--only", default="")
    ap.add_argument("--options", default=";".join(DEFAULT_OPTIONS),
                    help="option sets separated by ';' ('none' or empty: none added)")
    ap.add_argument("--dump", default="")
    ap.add_argument("--taps", default="auto",
                    help="the slice methods' schedule knob taps (auto, planar, packed)")
    ap.add_argument("--slice-set", action="append", default=[], metavar="KEY=VALUE",
                    help="a parameter or schedule knob for the slice methods (e.g. "
                         "loops=runtime, local=16x8); repeatable")
    ap.add_argument("--verbose-option", default="-cl-nv-verbose",
                    help="added to the dump's builds (NVIDIA: ptxas register report)")
    a = ap.parse_args(argv)
    size = tuple(int(x) for x in a.size.lower().split("x"))
    dev = get_device(a.device)
    print(dev.describe())
    _, view, gb = gbuffer(a.scene, size, dev)
    todo = [k for k in STAGES if not a.only or k in a.only.split(",")]
    cl = dev.cl
    build = cl.Program.build
    extra = {"now": ""}

    def patched(self, options=None, *args, **kw):
        opts = list(options or []) + extra["now"].split()
        return build(self, opts, *args, **kw)
    cl.Program.build = patched

    ao_src = run_stage("ao.ssao", {k: gb[k] for k in ("position", "normal", "depth")},
                       view, dev, samples=32, radius=0.5)["ao"]

    def run(label):
        stage, params, kind = STAGES[label]
        inputs = ({k: gb[k] for k in ("position", "normal", "depth")} if kind == "g"
                  else {"src": ao_src, "depth": gb["depth"]})
        if stage in ("ao.gtao", "ao.hbao", "ao.vbao"):
            if a.taps != "auto":
                params = {**params, "taps": a.taps}
            params = {**params, **dict(kv.split("=", 1) for kv in a.slice_set)}
        out = run_stage(stage, inputs, view, dev, **params)
        return out.get("ao", out.get("out")), out["_device_ms"]

    first = {}
    print("| stage | options | median ms | min ms | max abs diff vs first |")
    print("|---|---|---:|---:|---:|")
    for opts in a.options.split(";"):
        opts = "" if opts.strip() == "none" else opts.strip()
        extra["now"] = opts
        dev._programs.clear(); dev._kernels.clear()
        times = {k: [] for k in todo}
        outs = {}
        for r in range(a.runs + 1):
            for k in todo:
                img, ms = run(k)
                if r:
                    times[k].append(ms)
                else:
                    outs[k] = img
        for k in todo:
            ref = first.setdefault(k, outs[k])
            diff = float(np.nanmax(np.abs(outs[k].astype(np.float64) - ref)))
            print(f"| {k} | `{opts or '(none)'}` | {statistics.median(times[k]):.4f} | "
                  f"{min(times[k]):.4f} | {diff:.2e} |", flush=True)
    if a.dump:
        d = Path(a.dump)
        d.mkdir(parents=True, exist_ok=True)
        for opts in ("", a.verbose_option):
            extra["now"] = opts
            dev._programs.clear(); dev._kernels.clear(); dev._kernels.clear()
            for k in todo:
                run(k)
            for key, prog in dev._programs.items():
                file, _, defines = key
                tag = "-".join([Path(file).stem] + [f"{n}{v}" for n, v in defines
                                                    if n.isupper()])[:150]
                if opts:
                    log = prog.get_build_info(dev.cl_device, cl.program_build_info.LOG)
                    (d / f"{tag}.log").write_text(f"{defines}\n{log}")
                else:
                    binary = prog.get_info(cl.program_info.BINARIES)[0]
                    (d / f"{tag}.ptx").write_bytes(binary)
        print(f"wrote {len(list(d.iterdir()))} files under {d}")


if __name__ == "__main__":
    main()
