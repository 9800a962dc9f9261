"""PNG plots a person reads at a glance: `pareto.png` (error against device time, one
series per technique, the Pareto frontier drawn, one panel per device and size) and
`scaling.png` (bench: time against pixel count per device and stage, log axes)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

MARKERS = "osD^vP*Xh<>"


def _pyplot():
    import matplotlib
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt
    return plt


def _save(fig, path: Path) -> None:
    from ..output import _atomic_write
    _atomic_write(Path(path), lambda t: fig.savefig(t, format="png", dpi=120))


def pareto_plot(rows: list[dict], path: str | Path, metric: str = "rmse") -> None:
    """Error (`metric`, default RMSE) against median device ms after the G-buffer, means
    over scenes and cameras per technique and setting; one panel per (device, size)."""
    from .sweep import summarise
    plt = _pyplot()
    entries = [e for e in summarise(rows) if e["time_ms"] is not None and e[metric] is not None]
    panels = sorted({(e["device"], e["size"]) for e in entries})
    techniques = sorted({e["technique"] for e in entries})
    n = max(1, len(panels))
    cols = min(n, 2)
    rws = (n + cols - 1) // cols
    fig, axes = plt.subplots(rws, cols, figsize=(7.5 * cols, 5.2 * rws), squeeze=False)
    cmap = plt.get_cmap("tab10")
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    scenes = sorted({r["scene"] for r in rows})
    for ax, (device, size) in zip(axes.flat, panels or [("no rows", "")]):
        mine = [e for e in entries if e["device"] == device and e["size"] == size]
        for i, tech in enumerate(techniques):
            pts = sorted((e for e in mine if e["technique"] == tech), key=lambda e: e["time_ms"])
            if not pts:
                continue
            ax.plot([e["time_ms"] for e in pts], [e[metric] for e in pts],
                    marker=MARKERS[i % len(MARKERS)], color=cmap(i % 10), linestyle=":",
                    markersize=7, label=tech)
        front = sorted((e for e in mine if e["pareto"]), key=lambda e: e["time_ms"])
        if front:
            xs = [e["time_ms"] for e in front]
            ys = [e[metric] for e in front]
            ax.step(xs, ys, where="post", color="black", linewidth=1.6, alpha=0.7,
                    label="Pareto frontier", zorder=1)
            ax.scatter(xs, ys, s=140, facecolors="none", edgecolors="black", linewidths=1.4,
                       zorder=3)
            for e in front:
                ax.annotate(e["setting"], (e["time_ms"], e[metric]), textcoords="offset points",
                            xytext=(5, 5), fontsize=8, color="0.25")
        if mine and max(e["time_ms"] for e in mine) > 5 * max(min(e["time_ms"] for e in mine),
                                                                1e-9):
            ax.set_xscale("log")
        ax.set_xlabel("device time after the G-buffer (ms, median per frame)")
        ax.set_ylabel(f"{metric.upper()} against ray-traced AO (mask pixels, AO units)")
        ax.set_title(f"{device} — {size}", fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=9, loc="best")
    fig.suptitle(f"Accuracy against cost — {', '.join(scenes)} "
                 "(lower left is better)", fontsize=11)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)


def scaling_plot(rows: list[dict], path: str | Path) -> None:
    """Bench rows → median ms against pixel count, log-log, one line per device × node;
    one panel per graph."""
    plt = _pyplot()
    graphs = sorted({r["graph"] for r in rows}) or ["no rows"]
    fig, axes = plt.subplots(1, len(graphs), figsize=(7.5 * len(graphs), 5.2), squeeze=False)
    cmap = plt.get_cmap("tab10")
    for ax, graph in zip(axes.flat, graphs):
        mine = [r for r in rows if r["graph"] == graph]
        series = sorted({(r["device"], r["driver"], r["node"]) for r in mine})
        devices = sorted({s[0] for s in series})
        nodes = sorted({s[2] for s in series})
        for device, driver, node in series:
            pts = sorted((r["pixels"], r["median_ms"]) for r in mine
                         if (r["device"], r["driver"], r["node"]) == (device, driver, node))
            pts = [p for p in pts if p[1] > 0]
            if not pts:
                continue
            host = any(r["clock"] == "host" for r in mine if r["node"] == node)
            name = node + (" (host)" if host else "")
            label = name if len(devices) == 1 else f"{name} · {device} (driver {driver})"
            ax.plot(*zip(*pts), marker=MARKERS[devices.index(device) % len(MARKERS)],
                    color=cmap(nodes.index(node) % 10), label=label)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("pixels per frame")
        ax.set_ylabel("median time per frame (ms; device, host for host stages)")
        drivers = sorted({s[1] for s in series})
        title = graph if len(devices) != 1 else \
            f"{graph} — {devices[0]} (driver {', '.join(drivers)})"
        ax.set_title(title, fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)
