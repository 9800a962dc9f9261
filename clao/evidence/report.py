"""`clao report DIR`: one self-contained `DIR/report.html` for a render, bench or sweep folder.

The page needs no network: plotly.js is inlined once, images are inlined as thumbnails
(base64 PNG) and link to the full-size files beside the report. Plots are plotly figures;
the only hand-written JavaScript is page plumbing (the before/after slider, sorting a table,
opening a sweep point's images on click).

What a folder is, is read from the file it holds: `sweep.json` (a sweep), `bench.json` (a
bench), `report.json` (a render). A folder with none of them is a user's mistake.
"""
from __future__ import annotations

import base64
import html
import io
import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from ..errors import UserError

THUMB_WIDTH = 480          # pixels; thumbnails are inlined, the full-size file is linked
REPORT_NAME = "report.html"


# ---------------------------------------------------------------------------------------------
# entry point

def folder_kind(folder: Path) -> str:
    """'sweep', 'tune', 'bench' or 'render', from the file the folder holds."""
    for name, kind in (("sweep.json", "sweep"), ("tune.json", "tune"),
                       ("bench.json", "bench"), ("report.json", "render")):
        if (folder / name).is_file():
            return kind
    raise UserError(f"{folder} holds no report.json, bench.json, sweep.json or tune.json",
                    fix="pass the --out folder of a `clao render`, `clao bench`, "
                        "`clao sweep` or `clao tune` run")


def build_report(folder: str | Path) -> Path:
    """Write `folder/report.html` and return its path."""
    folder = Path(folder)
    if not folder.is_dir():
        raise UserError(f"{folder} is not a folder", fix="pass the --out folder of a run")
    kind = folder_kind(folder)
    builder = {"render": _render_page, "bench": _bench_page, "sweep": _sweep_page,
               "tune": _tune_page}[kind]
    title, body = builder(folder)
    page = _page(title, body)
    target = folder / REPORT_NAME
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=".report.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(page)
        os.chmod(tmp, 0o644)
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return target


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise UserError(f"{path} is not readable JSON ({exc})",
                        file=str(path), fix="re-run the command that wrote it") from None


# ---------------------------------------------------------------------------------------------
# page pieces

_CSS = """
body{font:14px/1.45 system-ui,sans-serif;margin:24px auto;max-width:1280px;color:#222;padding:0 16px}
h1{font-size:22px;margin:0 0 4px} h2{font-size:18px;margin:28px 0 8px;border-bottom:1px solid #ddd}
.meta{color:#555} table{border-collapse:collapse;margin:8px 0} td,th{padding:3px 8px;
border-bottom:1px solid #eee;text-align:left;vertical-align:top} th{background:#f4f4f4}
table.sortable th{cursor:pointer} table.sortable th:after{content:" \\2195";color:#aaa}
.row{display:flex;flex-wrap:wrap;gap:16px} figure{margin:0} figcaption{color:#555;font-size:12px}
.thumb{max-width:100%;image-rendering:auto;border:1px solid #ccc}
.cmp{position:relative;display:inline-block;line-height:0} .cmp .top{position:absolute;top:0;left:0;
overflow:hidden;height:100%;border-right:2px solid #e33} .cmp .top img{max-width:none}
.tablewrap{overflow-x:auto;max-width:100%}
code{background:#f4f4f4;padding:0 3px} .note{color:#555;font-size:12px}
"""

_PAGE_JS = """
function claoSlide(id, v){document.getElementById(id).style.width = v + '%';}
function claoFlip(id){const a=document.getElementById(id);const s=a.dataset;
  const next = s.showing==='a' ? 'b' : 'a'; a.src = s[next]; s.showing = next;
  document.getElementById(id+'-label').textContent = s[next+'label'];}
function claoSort(th){const table=th.closest('table');const idx=[...th.parentNode.children].indexOf(th);
  const body=table.tBodies[0];const rows=[...body.rows];const asc=th.dataset.asc!=='1';
  th.dataset.asc = asc ? '1' : '0';
  const key=r=>{const t=r.cells[idx].dataset.v ?? r.cells[idx].textContent;const n=parseFloat(t);
    return isNaN(n) ? t : n;};
  rows.sort((a,b)=>{const x=key(a),y=key(b);const c=(typeof x===typeof y)?(x<y?-1:x>y?1:0)
    :(typeof x==='number'?-1:1);return asc?c:-c;});
  rows.forEach(r=>body.appendChild(r));}
"""


def _page(title: str, body: str) -> str:
    from plotly.offline import get_plotlyjs
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{html.escape(title)}</title><style>{_CSS}</style>"
            f"<script>{get_plotlyjs()}</script><script>{_PAGE_JS}</script></head>"
            f"<body>{body}</body></html>\n")


def _esc(value: Any) -> str:
    return html.escape(str(value))


def _fmt(value: Any, digits: int = 4) -> str:
    if value is None:
        return "–"
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return f"{value:.{digits}g}"
    if isinstance(value, (list, tuple)):
        return "×".join(_fmt(v) for v in value) if all(
            isinstance(v, int) for v in value) else json.dumps(value)
    if isinstance(value, dict):
        return ", ".join(f"{k}={_fmt(v)}" for k, v in value.items())
    return str(value)


def _table(head: list[str], rows: Iterable[list[Any]], sortable: bool = False,
           table_id: str = "") -> str:
    cls = ' class="sortable"' if sortable else ""
    tid = f' id="{table_id}"' if table_id else ""
    onclick = ' onclick="claoSort(this)"' if sortable else ""
    out = [f'<div class="tablewrap"><table{cls}{tid}><thead><tr>']
    out += [f"<th{onclick}>{_esc(h)}</th>" for h in head]
    out.append("</tr></thead><tbody>")
    for row in rows:
        cells = []
        for v in row:
            sort_key = f' data-v="{_esc(v)}"' if isinstance(v, (int, float)) and v is not None \
                and not isinstance(v, bool) else ""
            cells.append(f"<td{sort_key}>{v if isinstance(v, _Raw) else _esc(_fmt(v))}</td>")
        out.append("<tr>" + "".join(cells) + "</tr>")
    out.append("</tbody></table></div>")
    return "".join(out)


class _Raw(str):
    """A table cell that is already HTML."""


def _figure_html(fig, div_id: str, post_script: str | None = None) -> str:
    fig.update_layout(margin=dict(l=60, r=20, t=40, b=50), template="plotly_white")
    return fig.to_html(full_html=False, include_plotlyjs=False, div_id=div_id,
                       post_script=post_script, config={"displaylogo": False})


# ---------------------------------------------------------------------------------------------
# images

def _thumbnail(path: Path, width: int = THUMB_WIDTH) -> str:
    """A data: URI of a PNG thumbnail of `path`, at most `width` pixels wide."""
    import imageio.v3 as iio
    from PIL import Image as PILImage

    pixels = iio.imread(path)
    img = PILImage.fromarray(pixels)
    if img.width > width:
        img = img.resize((width, max(1, round(img.height * width / img.width))),
                         PILImage.LANCZOS)
    buf = io.BytesIO()
    img.save(buf, format="PNG", optimize=True)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


DISPLAY_MIN = 320         # small renders are shown enlarged (pixelated), never below this


def _display_width(path: Path) -> int:
    from PIL import Image as PILImage
    with PILImage.open(path) as img:
        return int(min(THUMB_WIDTH, max(DISPLAY_MIN, img.width)))


def _img(path: Path, alt: str, extra: str = "") -> str:
    w = _display_width(path)
    return (f'<img class="thumb" alt="{_esc(alt)}" src="{_thumbnail(path)}" width="{w}" '
            f'style="image-rendering:{"pixelated" if w > THUMB_WIDTH - 1 else "auto"}" {extra}>')


def _figure(folder: Path, name: str, caption: str) -> str:
    path = folder / name
    if not path.is_file():
        return ""
    return (f'<figure><a href="{_esc(name)}">{_img(path, caption)}</a><figcaption>{_esc(caption)} '
            f'(<a href="{_esc(name)}">{_esc(name)}</a>)</figcaption></figure>')


def _slider(folder: Path, below: str, above: str, label_below: str, label_above: str,
            ident: str) -> str:
    """Two same-size images, one over the other; a range input moves the cut."""
    a, b = folder / below, folder / above
    if not (a.is_file() and b.is_file()):
        return ""
    w = _display_width(a)
    return (f'<figure style="width:{w}px"><div class="cmp">{_img(a, label_below)}'
            f'<div class="top" id="{ident}" style="width:50%">{_img(b, label_above)}</div></div>'
            f'<input type="range" min="0" max="100" value="50" style="width:{w}px" '
            f'oninput="claoSlide(\'{ident}\', this.value)" aria-label="compare">'
            f'<figcaption>left of the cut: {_esc(label_above)} (<a href="{_esc(above)}">'
            f'{_esc(above)}</a>); right: {_esc(label_below)} (<a href="{_esc(below)}">'
            f'{_esc(below)}</a>)</figcaption></figure>')


def _flip(folder: Path, first: str, second: str, label_first: str, label_second: str,
          ident: str) -> str:
    """One image that swaps between two on click (a flip comparison)."""
    a, b = folder / first, folder / second
    if not (a.is_file() and b.is_file()):
        return ""
    ua, ub = _thumbnail(a), _thumbnail(b)
    w = _display_width(a)
    return (f'<figure><img class="thumb" id="{ident}" src="{ua}" data-a="{ua}" data-b="{ub}" '
            f'width="{w}" style="image-rendering:pixelated;cursor:pointer" '
            f'data-alabel="{_esc(label_first)}" data-blabel="{_esc(label_second)}" '
            f'data-showing="a" onclick="claoFlip(\'{ident}\')" '
            f'alt="flip comparison"><figcaption>click to flip; showing <b id="{ident}-label">'
            f'{_esc(label_first)}</b> (<a href="{_esc(first)}">{_esc(first)}</a>, '
            f'<a href="{_esc(second)}">{_esc(second)}</a>)</figcaption></figure>')


# ---------------------------------------------------------------------------------------------
# render folders

_REFERENCE_NAMES = ("reference.npy", "ao_reference.npy", "rtao.npy")


def _render_page(folder: Path) -> tuple[str, str]:
    import plotly.graph_objects as go

    rep = _read_json(folder / "report.json")
    dev = rep.get("device", {})
    title = f"clao render — {rep.get('scene', '?')} / {rep.get('graph', '?')}"
    parts = [f"<h1>{_esc(title)}</h1>",
             f'<p class="meta">{_esc(_fmt(rep.get("size")))} px, seed {_esc(rep.get("seed"))}; '
             f'device <b>{_esc(dev.get("name", "?"))}</b> ({_esc(dev.get("type", "?"))}, '
             f'{_esc(dev.get("platform", "?"))}, driver {_esc(dev.get("driver", "?"))}); '
             f'total device {_fmt(rep.get("total_device_ms"))} ms, transfers '
             f'{_fmt(rep.get("transfer_ms"))} ms, load {_fmt(rep.get("load_ms"))} ms, '
             f'wall {_fmt(rep.get("wall_ms"))} ms</p>']

    shown: set[str] = set()
    before_after = _slider(folder, "image_no_ao.png", "image.png", "without AO", "with AO",
                           "slide-image")
    if before_after:
        shown |= {"image_no_ao.png", "image.png"}
        parts += ["<h2>Before and after</h2>", f'<div class="row">{before_after}'
                  f'{_figure(folder, "image_no_ao.png", "without AO")}'
                  f'{_figure(folder, "image.png", "with AO")}</div>']
    ao_figs = [(n, c) for n, c in (("ao_raw.png", "AO, raw"), ("ao.png", "AO, denoised"))
               if (folder / n).is_file()]
    if ao_figs:
        shown |= {n for n, _ in ao_figs}
        parts += ["<h2>Ambient occlusion</h2>",
                  '<div class="row">' + "".join(_figure(folder, n, c) for n, c in ao_figs)
                  + "</div>"]

    parts.append(_reference_section(folder, rep, shown))

    stages = rep.get("stages", [])
    if stages:
        on_device = [s for s in stages if s.get("device_ms") is not None]
        on_host = [s for s in stages if s.get("device_ms") is None]
        fig = go.Figure()
        fig.add_bar(y=[s["node"] for s in on_device], x=[s["device_ms"] for s in on_device],
                    orientation="h", name="device ms (profiling events)",
                    text=[f"{s['device_ms']:.3g} ms" for s in on_device], textposition="auto",
                    hovertext=[s["stage"] for s in on_device])
        fig.update_layout(title="Device time per stage (OpenCL profiling events)",
                          xaxis_title="milliseconds", yaxis=dict(autorange="reversed"),
                          height=140 + 34 * max(1, len(on_device)))
        parts += ["<h2>Timing</h2>", _figure_html(fig, "timing")]
        if on_host:
            parts.append('<p class="note">Host-side stages (no device time): ' + ", ".join(
                f"{_esc(s['node'])} ({_esc(s['stage'])}) {_fmt(s.get('host_ms'))} ms host"
                for s in on_host) + "</p>")
        parts.append(_table(["node", "stage", "device ms", "host ms", "parameters"],
                            [[s["node"], s["stage"], s.get("device_ms"), s.get("host_ms"),
                              s.get("params", {})] for s in stages]))

    culled = rep.get("culled", [])
    parts.append("<h2>Plan</h2>")
    parts.append(_table(["culled node", "why"], [[c["node"], c["reason"]] for c in culled])
                 if culled else "<p>No node was culled.</p>")
    for nw in rep.get("not_written", []):
        parts.append(f"<p class=note>not written: {_esc(_fmt(nw))}</p>")
    if rep.get("png_ranges"):
        parts.append(_table(["PNG", "value range encoded"],
                            [[k, v] for k, v in rep["png_ranges"].items()]))
    rest = sorted(p.name for p in folder.glob("*.png") if p.name not in shown)
    if rest:
        parts += ["<h2>Other outputs</h2>", '<div class="row">'
                  + "".join(_figure(folder, n, n[:-4]) for n in rest) + "</div>"]
    return title, "".join(parts)


def _reference_section(folder: Path, rep: dict, shown: set[str]) -> str:
    """AO against the ray-traced reference, where the folder holds one."""
    ref_path = next((folder / n for n in _REFERENCE_NAMES if (folder / n).is_file()), None)
    have_error_png = (folder / "ao_error.png").is_file()
    if ref_path is None and not have_error_png:
        return ""
    out = ["<h2>Against the reference</h2>"]
    if ref_path is not None and (folder / "ao.npy").is_file():
        ao = np.load(folder / "ao.npy")
        ref = np.load(ref_path)
        if ao.shape == ref.shape:
            mask = np.load(folder / "gbuffer.mask.npy") if (
                folder / "gbuffer.mask.npy").is_file() else None
            ref_png = ref_path.with_suffix(".png").name
            if not (folder / ref_png).is_file():
                from ..output import to_png_pixels
                import imageio.v3 as iio
                iio.imwrite(folder / ref_png, to_png_pixels(ref, "unit")[0])
            from .metrics import compare
            from .reference import Reference
            mask = np.isfinite(ref).astype(np.float32) if mask is None else mask
            if not have_error_png:     # a user's own reference.npy: the sweep's error images
                from .images import write_error_images
                write_error_images(folder, ao, Reference(ref, np.zeros_like(ref), mask),
                                   label=str(rep.get("graph", "technique")))
                have_error_png = True
            m = compare(ao, ref, mask)
            if m["pixels"]:
                out.append(f"<p>Over {m['pixels']} pixels: MAE {m['mae']:.4g}, RMSE "
                           f"{m['rmse']:.4g}, SSIM {m['ssim']:.4g}, bias (mean AO − "
                           f"reference) {m['bias']:+.4g}; positive means too bright.</p>")
            out.append('<div class="row">' + _flip(folder, "ao.png", ref_png, "technique (ao)",
                                                    "reference", "flip-ref") + "</div>")
            shown |= {ref_png}
    row = "".join(_figure(folder, n, c) for n, c in (
        ("ao_error.png", "signed error, with colour bar"),
        ("compare.png", "reference, technique and error side by side")))
    shown |= {"ao_error.png", "compare.png"}
    out.append(f'<div class="row">{row}</div>')
    return "".join(out)


# ---------------------------------------------------------------------------------------------
# bench folders

def _bench_rows(folder: Path) -> list[dict]:
    data = _read_json(folder / "bench.json")
    rows = data.get("rows", data) if isinstance(data, dict) else data
    if not isinstance(rows, list):
        raise UserError(f"{folder / 'bench.json'} holds no rows", file=str(folder / "bench.json"),
                        fix="re-run `clao bench`")
    return rows


def _pixels(size: Any) -> int:
    if isinstance(size, str) and "x" in size:
        w, h = size.split("x")
        return int(w) * int(h)
    return int(size[0]) * int(size[1])


def _bench_page(folder: Path) -> tuple[str, str]:
    import plotly.graph_objects as go

    rows = _bench_rows(folder)
    title = "clao bench"
    parts = [f"<h1>{title}</h1>",
             f'<p class="meta">{len(rows)} rows from <a href="bench.json">bench.json</a></p>']
    series: dict[tuple, list[dict]] = {}
    for r in rows:
        key = (r.get("device", "?"), r.get("driver", ""), r.get("graph", ""),
               r.get("scene", ""), r.get("node", "?"))
        series.setdefault(key, []).append(r)
    fig = go.Figure()
    for (device, driver, graph, scene, node), rs in sorted(series.items()):
        rs = sorted(rs, key=lambda r: _pixels(r["size"]))
        fig.add_scatter(
            x=[_pixels(r["size"]) for r in rs], y=[r.get("median_ms") for r in rs],
            mode="lines+markers",
            name=f"{node}{' (host)' if rs[0].get('clock') == 'host' else ''} · {device} "
                 f"{driver}".strip(),
            text=[f"{graph}/{scene} {_fmt(r['size'])}" for r in rs],
            hovertemplate="%{text}<br>%{x} px<br>%{y:.4g} ms<extra>%{fullData.name}</extra>")
    fig.update_layout(title="Median time against pixel count, per device and stage",
                      xaxis=dict(type="log", title="pixels (W×H)"),
                      yaxis=dict(type="log", title="median time per run, ms"), height=520)
    parts += ["<h2>Scaling</h2>", _figure_html(fig, "scaling")]
    if (folder / "scaling.png").is_file():
        parts.append(_figure(folder, "scaling.png", "scaling.png as written by clao bench"))
    head = ["device", "driver", "graph", "scene", "size", "node", "stage", "clock",
            "median ms", "min ms", "max ms", "runs"]
    extra = sorted({k for r in rows for k in r} - {
        "device", "driver", "graph", "scene", "size", "node", "stage", "clock", "median_ms",
        "min_ms", "max_ms", "runs", "platform"})
    parts.append("<h2>All rows</h2>")
    parts.append(_table(head + extra, (
        [r.get("device"), r.get("driver"), r.get("graph"), r.get("scene"), r.get("size"),
         r.get("node"), r.get("stage"), r.get("clock"), r.get("median_ms"), r.get("min_ms"),
         r.get("max_ms"), r.get("runs")] + [r.get(k) for k in extra] for r in rows),
        sortable=True, table_id="bench-table"))
    return title, "".join(parts)


# ---------------------------------------------------------------------------------------------
# sweep folders

ERROR_KEYS = ("mae", "rmse", "rmse_corrected", "psnr", "ssim", "bias")


def _sweep_rows(folder: Path) -> list[dict]:
    data = _read_json(folder / "sweep.json")
    rows = data.get("rows", data) if isinstance(data, dict) else data
    if not isinstance(rows, list):
        raise UserError(f"{folder / 'sweep.json'} holds no rows", file=str(folder / "sweep.json"),
                        fix="re-run `clao sweep`")
    return rows


def _row_value(row: dict, *names: str) -> Any:
    for n in names:
        if n in row and row[n] is not None:
            return row[n]
    return None


def _row_time(row: dict) -> float | None:
    v = _row_value(row, "total_device_ms", "device_ms", "time_ms")
    return float(v) if isinstance(v, (int, float)) else None


def _row_technique(row: dict) -> str:
    return str(_row_value(row, "technique", "ao_stage", "graph") or "?")


def _row_params(row: dict) -> dict:
    p = _row_value(row, "params", "overrides", "parameters")
    return p if isinstance(p, dict) else {}


def _row_images(folder: Path, row: dict) -> list[str]:
    """Relative paths of the images a row links to, where the sweep kept them."""
    imgs = _row_value(row, "images", "files")
    if isinstance(imgs, dict):
        imgs = list(imgs.values())
    out = []
    for v in imgs or []:
        for p in (v if isinstance(v, list) else [v]):
            p = Path(str(p))
            rel = p if not p.is_absolute() else (p.relative_to(folder) if p.is_relative_to(
                folder) else None)
            if rel is not None and str(rel).endswith(".png") and (folder / rel).is_file():
                out.append(rel.as_posix())
    return out


def pareto_front(points: list[tuple[float, float]]) -> list[int]:
    """Indices of the points no other point beats in both time and error (lower is better),
    in order of increasing time."""
    order = sorted(range(len(points)), key=lambda i: (points[i][0], points[i][1]))
    front, best = [], math.inf
    for i in order:
        if points[i][1] < best:
            front.append(i)
            best = points[i][1]
    return front


def _sweep_page(folder: Path) -> tuple[str, str]:
    from plotly.subplots import make_subplots

    rows = _sweep_rows(folder)
    title = "clao sweep"
    err_key = next((k for k in ("mae", "rmse") if any(r.get(k) is not None for r in rows)),
                   "mae")
    usable = [r for r in rows if _row_time(r) is not None and isinstance(r.get(err_key),
                                                                         (int, float))]
    devices = sorted({str(r.get("device", "?")) for r in usable}) or ["?"]
    parts = [f"<h1>{title}</h1>",
             f'<p class="meta">{len(rows)} rows; error is {err_key.upper()} of <code>ao</code> '
             f"against the ray-traced reference over mask pixels; time is the device time of "
             f"every node after the G-buffer (median over runs). Hover a point for its "
             f"parameters, click it to open its images.</p>"]
    fig = make_subplots(rows=1, cols=len(devices), subplot_titles=devices, shared_yaxes=True)
    techniques = sorted({_row_technique(r) for r in usable})
    palette = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2",
               "#17becf", "#bcbd22", "#7f7f7f"]
    for col, device in enumerate(devices, start=1):
        on_dev = [r for r in usable if str(r.get("device", "?")) == device]
        for ti, tech in enumerate(techniques):
            rs = [r for r in on_dev if _row_technique(r) == tech]
            if not rs:
                continue
            hover = [_hover_text(r, err_key) for r in rs]
            links = [(_row_images(folder, r) or [""])[0] for r in rs]
            fig.add_scatter(x=[_row_time(r) for r in rs], y=[r[err_key] for r in rs],
                            mode="markers", name=tech, legendgroup=tech,
                            showlegend=col == 1, marker=dict(size=9, color=palette[ti % 10]),
                            text=hover, customdata=links,
                            hovertemplate="%{text}<extra></extra>", row=1, col=col)
        pts = [(_row_time(r), float(r[err_key])) for r in on_dev]
        front = pareto_front(pts)
        if front:
            fig.add_scatter(x=[pts[i][0] for i in front], y=[pts[i][1] for i in front],
                            mode="lines", name="Pareto front", legendgroup="front",
                            showlegend=col == 1, line=dict(color="black", dash="dash",
                                                           shape="hv"),
                            hoverinfo="skip", row=1, col=col)
        fig.update_xaxes(title_text="device time, ms", type="log", row=1, col=col)
    fig.update_yaxes(title_text=f"{err_key.upper()} against reference", row=1, col=1)
    fig.update_layout(title="Error against device time", height=560)
    click = ("document.getElementById('{plot_id}').on('plotly_click', function(d){"
             "var u = d.points[0].customdata; if (u) { window.open(u, '_blank'); }});")
    parts += ["<h2>Pareto plot</h2>", _figure_html(fig, "pareto", post_script=click)]
    if (folder / "pareto.png").is_file():
        parts.append(_figure(folder, "pareto.png", "pareto.png as written by clao sweep"))
    parts += ["<h2>Best setting under each time budget</h2>", _budget_reading(usable, err_key)]
    param_keys = sorted({k for r in rows for k in _row_params(r)})
    head = ["technique", "graph", "scene", "size", "device"] + param_keys + [
        "device ms"] + [k for k in ERROR_KEYS if any(k in r for r in rows)] + ["images"]
    table_rows = []
    for r in rows:
        p = _row_params(r)
        imgs = _row_images(folder, r)
        table_rows.append(
            [_row_technique(r), r.get("graph"), _row_value(r, "scene", "scene_name"),
             r.get("size"), r.get("device")] + [p.get(k) for k in param_keys]
            + [_row_time(r)] + [r.get(k) for k in ERROR_KEYS if any(k in x for x in rows)]
            + [_Raw(" ".join(f'<a href="{_esc(i)}">{_esc(Path(i).name)}</a>' for i in imgs))])
    parts += ["<h2>All rows</h2>", _table(head, table_rows, sortable=True,
                                          table_id="sweep-table")]
    return title, "".join(parts)


def _hover_text(row: dict, err_key: str) -> str:
    bits = [f"<b>{html.escape(_row_technique(row))}</b> ({html.escape(str(row.get('graph')))})",
            f"scene {html.escape(str(_row_value(row, 'scene', 'scene_name')))}, "
            f"{html.escape(_fmt(row.get('size')))}"]
    bits += [f"{html.escape(k)} = {html.escape(_fmt(v))}" for k, v in _row_params(row).items()]
    bits.append(f"{err_key.upper()} {_fmt(row.get(err_key))}, {_fmt(_row_time(row))} ms")
    return "<br>".join(bits)


def _budget_reading(rows: list[dict], err_key: str) -> str:
    """For budgets at the row times' quantiles: the lowest-error row that fits, per device."""
    if not rows:
        return "<p>No row has both a time and an error.</p>"
    lines = []
    for device in sorted({str(r.get("device", "?")) for r in rows}):
        on_dev = [r for r in rows if str(r.get("device", "?")) == device]
        times = sorted({_row_time(r) for r in on_dev})
        budgets = sorted({times[min(len(times) - 1, int(q * (len(times) - 1) + 0.5))]
                          for q in (0.0, 0.25, 0.5, 0.75, 1.0)})
        items = []
        for b in budgets:
            fits = [r for r in on_dev if _row_time(r) <= b]
            best = min(fits, key=lambda r: r[err_key])
            params = _fmt(_row_params(best)) or "defaults"
            items.append(f"<li>within <b>{_fmt(b)} ms</b>: {_esc(_row_technique(best))} "
                         f"({_esc(params)}), {err_key.upper()} {_fmt(best[err_key])} at "
                         f"{_fmt(_row_time(best))} ms</li>")
        lines.append(f"<p>On <b>{_esc(device)}</b>:</p><ul>{''.join(items)}</ul>")
    return "".join(lines)


# ---------------------------------------------------------------------------------------------
# tune folders

def _tune_page(folder: Path) -> tuple[str, str]:
    """The tune page, read from tune.json alone (trials.csv and best.yaml are written from
    the same record, so the page cannot disagree with them)."""
    import plotly.graph_objects as go

    summary = _read_json(folder / "tune.json")
    metric = str(summary.get("metric", "mae")).upper()
    direction = "higher is better" if summary.get("higher_is_better") else "lower is better"
    budget = summary.get("budget_ms")
    remeasure = summary.get("remeasure", {})
    sizes = summary.get("sizes") or {}
    size_text = ", ".join(f"{n} {_fmt(list(wh))}" for n, wh in sizes.items()) or \
        _fmt(summary.get("size"))
    title = f"clao tune — {summary.get('graph', '?')}"
    parts = [f"<h1>{_esc(title)}</h1>",
             f'<p class="meta">scenes at {_esc(size_text)}; budget <b>{_fmt(budget)} ms</b> '
             f'of device time on {_esc(summary.get("device", "?"))} (driver '
             f'{_esc(summary.get("driver", "?"))}); {summary.get("trials", 0)} trials; '
             f'error is {metric} ({direction}) against the ray-traced reference '
             f'({summary.get("reference_samples", "?")} spp). Times are re-measured after '
             f'the search: the median of {_fmt(remeasure.get("runs"))} runs on every view, '
             f'the slowest view counting.</p>']
    best, default = summary.get("best"), summary.get("default") or {}

    def row(label, s):
        return [label, s.get("error_tuned_views"), s.get("error_held_out"), s.get("time_ms"),
                "yes" if s.get("met_budget") else "no", s.get("params", {})]

    trial = default.get("trial")
    rows = [row("default settings" + (f" (trial {trial})" if isinstance(trial, int) else ""),
                default)]
    if best:
        rows.append(row(f"best: {best.get('label')}", best))
    parts += ["<h2>Result</h2>",
              _table(["settings", f"{metric}, tuning views", f"{metric}, held-out views",
                      "device ms (re-measured)", "met the budget", "parameters"], rows)]
    if best is None:
        fastest = summary.get("fastest") or {}
        parts.append(f"<p><b>No setting met the budget; there is no best.yaml.</b> The "
                     f"fastest, {_esc(fastest.get('label', '?'))}, takes "
                     f"{_fmt(fastest.get('time_ms'))} ms re-measured.</p>")
    elif summary.get("note"):
        parts.append(f"<p><b>{_esc(summary['note'])}</b></p>")
    if best is not None:
        parts.append('<p>The ready graph: <a href="best.yaml">best.yaml</a>; every trial: '
                     '<a href="trials.csv">trials.csv</a>.</p>')
    records = summary.get("trial_records") or []
    keys = [d["key"] for d in summary.get("space", [])]
    done = [r for r in records if r.get("error") is not None and r.get("time_ms") is not None]
    if done:
        fig = go.Figure()
        groups = (("met the budget (re-measured)", "#2ca02c",
                   lambda r: r.get("met_budget") is True),
                  ("missed it when re-measured", "#ff7f0e",
                   lambda r: r.get("met_budget") is False),
                  ("within budget in the search", "#1f77b4",
                   lambda r: r.get("met_budget") is None and r.get("within_budget")),
                  ("over budget in the search", "#d62728",
                   lambda r: r.get("met_budget") is None and not r.get("within_budget")))
        for label, colour, pick in groups:
            rs = [r for r in done if pick(r)]
            if rs:
                fig.add_scatter(
                    x=[r["remeasured_ms"] if r.get("remeasured_ms") is not None
                       else r["time_ms"] for r in rs],
                    y=[r["error"] for r in rs], mode="markers", name=label,
                    marker=dict(color=colour, size=[14 if r.get("best") else 9 for r in rs],
                                symbol=["star" if r.get("best") else "circle" for r in rs]),
                    text=[f"trial {r['trial']}" + (" (best)" if r.get("best") else "") +
                          "<br>" + "<br>".join(f"{k} = {r['params'].get(k)}" for k in keys)
                          for r in rs],
                    hovertemplate="%{text}<br>%{x:.4g} ms, " + metric +
                                  " %{y:.4g}<extra></extra>")
        if budget:
            fig.add_vline(x=float(budget), line_dash="dash", annotation_text="budget")
        fig.update_layout(title="Trials: error against device time (re-measured where it was)",
                          xaxis_title="device time, ms",
                          yaxis_title=f"{metric} ({direction})", height=480)
        parts += ["<h2>Trial history</h2>", _figure_html(fig, "trials")]
    if records:
        head = ["trial", "state", *keys, metric.lower(), "time_ms", "within_budget",
                "remeasured_ms", "met_budget", "best"]
        parts.append(_table(head, ([r["trial"], r["state"], *[r["params"].get(k) for k in keys],
                                    r["error"], r["time_ms"], r["within_budget"],
                                    r["remeasured_ms"], r["met_budget"], r["best"]]
                                   for r in records), sortable=True, table_id="trials-table"))
    return title, "".join(parts)

