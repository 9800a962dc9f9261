"""PNG plots a person reads at a glance: `pareto.png` (error against device time, one
series per technique, the Pareto frontier drawn, one panel per device and size) and
`scaling.png` (bench: time against pixel count per device and stage, log axes)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

MARKERS = "osD^vP*Xh<>"


def _pyplot():
    import matplotlib
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt
    return plt


def _save(fig, path: Path, metadata: dict | None = None) -> None:
    from ..files import write_atomic
    write_atomic(Path(path), lambda t: fig.savefig(t, format="png", dpi=120,
                                                   metadata=metadata))


FRONT_KEY = "clao-front"     # the PNG text chunk naming the front the picture draws


def front_metadata(analysis) -> str:
    """What `pareto.png` says it draws (a PNG text chunk), for a reader or a test to set
    beside the report's plot: the metric and each panel's numbered front with its ties."""
    return json.dumps({"metric": analysis.metric.name, "panels": [
        {"device": p.device, "size": p.size,
         "front": [{"number": e.number, "key": e.key, "tied_with": e.tied_with}
                   for e in p.front]} for p in analysis.panels]})


def _apply_axis(ax, axis, which: str) -> None:
    from matplotlib.ticker import FixedLocator, NullFormatter, NullLocator
    setter = ax.set_xscale if which == "x" else ax.set_yscale
    setter("log" if axis.log else "linear")
    (ax.set_xlim if which == "x" else ax.set_ylim)(axis.lo, axis.hi)
    sub = ax.xaxis if which == "x" else ax.yaxis
    sub.set_major_locator(FixedLocator(axis.ticks))
    sub.set_ticklabels(axis.labels)
    sub.set_minor_formatter(NullFormatter())
    if not axis.log:
        sub.set_minor_locator(NullLocator())


def pareto_plot(analysis, path: str | Path, scenes: list[str] | None = None) -> None:
    """Error (the analysis's metric) against device time after the G-buffer, one panel per
    (device, size): every setting with its time and error intervals, one colour and marker
    per technique; the front (`front.analyse`) as a step line, its settings ringed and
    numbered, tied ones ringed dashed; a key under each panel naming every numbered
    setting by technique. Outliers sit at the axis's edge, marked with their value."""
    from .front import format_value, panel_view
    plt = _pyplot()
    m = analysis.metric
    panels = analysis.panels
    techniques = analysis.techniques
    cmap = plt.get_cmap("tab10")
    n = max(1, len(panels))
    cols = min(n, 2)
    rws = (n + cols - 1) // cols
    key_lines = max([len(p.front) for p in panels] + [1])
    key_h = 0.22 * key_lines + 0.35
    fig = plt.figure(figsize=(7.8 * cols, (5.0 + key_h) * rws), layout="constrained")
    outer = fig.add_gridspec(rws, cols)
    for idx in range(n):
        cell = outer[idx // cols, idx % cols].subgridspec(2, 1, height_ratios=[5.0, key_h],
                                                          hspace=0.05)
        ax, kax = fig.add_subplot(cell[0]), fig.add_subplot(cell[1])
        kax.set_axis_off()
        if idx >= len(panels):
            ax.set_visible(False)
            continue
        panel = panels[idx]
        view = panel_view(panel, m, techniques)
        tax, vax, offscale_rank = view.time_axis, view.value_axis, view.offscale_rank
        for i, tech, placed in view.series:
            colour, marker = cmap(i % 10), MARKERS[i % len(MARKERS)]
            ax.plot([e.time_ms for e, _, _ in placed], [y for _, y, _ in placed], linestyle=":",
                    color=colour, linewidth=1, alpha=0.7)
            inside = [(e, y) for e, y, off in placed if not off]
            if inside:
                ax.errorbar([e.time_ms for e, _ in inside], [y for _, y in inside],
                            xerr=[[e.time_ms - e.time_lo for e, _ in inside],
                                  [e.time_hi - e.time_ms for e, _ in inside]],
                            yerr=[[e.value - e.value_lo for e, _ in inside],
                                  [e.value_hi - e.value for e, _ in inside]],
                            fmt=marker, color=colour, markersize=7, elinewidth=1, capsize=2,
                            label=tech)
            for e, y, off in placed:
                if off:
                    ax.plot([e.time_ms], [y], marker="^" if off == "high" else "v",
                            color=colour, markersize=10, linestyle="none",
                            label=None if inside else tech)
                    # stagger the labels of off-scale points so that neighbours stay legible
                    k = offscale_rank[e.key]
                    dy = -(10 + 9 * (k % 3)) if off == "high" else 4 + 9 * (k % 3)
                    ax.annotate(f"{format_value(e.value, m)} (off scale)", (e.time_ms, y),
                                textcoords="offset points", xytext=(6, dy), fontsize=7,
                                color=colour)
        strict = sorted((e for e in panel.front if e.strict), key=lambda e: e.time_ms)
        if strict:
            # the staircase holds its last level to the right edge: slower buys no better
            xs = [e.time_ms for e in strict] + [tax.hi]
            ys = [vax.place(e.value)[0] for e in strict]
            ax.step(xs, ys + ys[-1:], where="post", color="black", linewidth=1.4, alpha=0.7,
                    zorder=1, label="Pareto front")
        for b in analysis.budgets:
            if tax.lo < b < tax.hi:
                ax.axvline(b, color="0.6", linewidth=0.8, linestyle=(0, (2, 3)), zorder=0)
                ax.annotate(f"{b:g} ms", (b, 1.0), xycoords=("data", "axes fraction"),
                            xytext=(2, -10), textcoords="offset points", fontsize=7,
                            color="0.45")
        for e in panel.front:
            y = vax.place(e.value)[0]
            ax.scatter([e.time_ms], [y], s=170, facecolors="none", edgecolors="black",
                       linewidths=1.3, linestyle="-" if e.strict else "--", zorder=3)
            ax.annotate(str(e.number), (e.time_ms, y), textcoords="offset points",
                        xytext=(7, 6 if e.number % 2 else -12), fontsize=9,
                        fontweight="bold", color="black", zorder=4)
        _apply_axis(ax, tax, "x")
        _apply_axis(ax, vax, "y")
        ax.set_xlabel("device time after the G-buffer (ms, median per frame, 95 % interval)")
        ax.set_ylabel(f"{m.label} against ray-traced AO ({m.direction})")
        ax.set_title(f"{panel.device} — {panel.size}", fontsize=10)
        ax.grid(True, which="major", alpha=0.3)
        ax.legend(fontsize=8, loc="best")
        lines = [f"{e.number}  {e.key}:  {e.time_ms:.3g} ms [{e.time_lo:.3g}–{e.time_hi:.3g}]"
                 f"{' noisy' if e.noisy else ''},  {m.label} {format_value(e.value, m)}"
                 + (f"  — tied with {', '.join(str(o.number) for o in panel.front if o.key in e.tied_with)}"
                    if e.tied_with else "") for e in panel.front]
        kax.text(0.0, 1.0, "front:\n" + "\n".join(lines) if lines else "no front",
                 va="top", ha="left", fontsize=8, family="monospace", transform=kax.transAxes)
    import textwrap
    corner = "upper left" if m.higher_is_better else "lower left"
    lines = [f"{m.label} against device time ({m.direction}: {corner} is best)"]
    if scenes:
        lines += textwrap.wrap("scenes: " + ", ".join(scenes), width=int(100 * cols))
    fig.suptitle("\n".join(lines), fontsize=11)
    _save(fig, path, metadata={FRONT_KEY: front_metadata(analysis)})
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
            pts = sorted((r["pixels"], r["median_ms"], r.get("median_ms_lo", r["median_ms"]),
                          r.get("median_ms_hi", r["median_ms"])) for r in mine
                         if (r["device"], r["driver"], r["node"]) == (device, driver, node))
            pts = [p for p in pts if p[1] > 0]
            if not pts:
                continue
            host = any(r["clock"] == "host" for r in mine if r["node"] == node)
            name = node + (" (host)" if host else "")
            label = name if len(devices) == 1 else f"{name} · {device} (driver {driver})"
            px, med, lo, hi = (np.array(v) for v in zip(*pts))
            ax.errorbar(px, med, yerr=[med - lo, hi - med], capsize=2, elinewidth=1,
                        marker=MARKERS[devices.index(device) % len(MARKERS)],
                        color=cmap(nodes.index(node) % 10), label=label)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("pixels per frame")
        ax.set_ylabel("median time per frame, 95 % interval (ms; device, host for host stages)")
        drivers = sorted({s[1] for s in series})
        title = graph if len(devices) != 1 else \
            f"{graph} — {devices[0]} (driver {', '.join(drivers)})"
        ax.set_title(title, fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)
