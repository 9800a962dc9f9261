"""Write the golden outputs that `tests/test_golden.py` holds every packaged graph to.

Every output (AO and colour) of every packaged graph on the demo scene at 160x90, seed 0,
on PoCL, one `.npz` per graph, plus `golden.json` saying which commit, device and CPU made
them. They were made from the commit before the structure redesign, so that the redesign
(and any later change that means to keep outputs) is checked against what users saw.

    python tests/golden/make_golden.py        # rewrites tests/golden/*.npz and golden.json
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
SIZE = (160, 90)


def pocl_spec() -> str:
    from clao.device import all_devices
    for pi, di, platform, _ in all_devices():
        if "portable" in platform.name.lower() or "pocl" in platform.name.lower():
            return f"{pi}:{di}"
    raise SystemExit("no PoCL device present: pip install pocl-binary-distribution")


def main() -> int:
    import clao
    from clao.resources import packaged_names
    from clao.runtimes import cpu_identity
    spec = pocl_spec()
    made = {}
    for name in packaged_names("graphs"):
        result = clao.render("demo", graph=name, device=spec, size=SIZE, seed=0)
        np.savez_compressed(HERE / f"{name}.npz",
                            **{k: np.asarray(v, np.float32) for k, v in result.outputs.items()})
        made[name] = sorted(result.outputs)
        device = result.report["device"]
        print(f"{name}: {', '.join(sorted(result.outputs))}")
    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                            cwd=HERE).stdout.strip()
    (HERE / "golden.json").write_text(json.dumps(
        {"commit": commit, "size": list(SIZE), "seed": 0, "scene": "demo", "device": device,
         "cpu": cpu_identity(), "graphs": made}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
