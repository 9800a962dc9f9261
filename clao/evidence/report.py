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
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from ..errors import UserError
from ..files import write_text_atomic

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


def build_report(folder: str | Path, metric: str | None = None,
                 budgets: list[float] | None = None) -> Path:
    """Write `folder/report.html` and return its path. `metric` and `budgets` (a sweep's
    page ranks by them) default to the sweep's own."""
    folder = Path(folder)
    if not folder.is_dir():
        raise UserError(f"{folder} is not a folder", fix="pass the --out folder of a run")
    kind = folder_kind(folder)
    builder = {"render": _render_page, "bench": _bench_page, "sweep": _sweep_page,
               "tune": _tune_page}[kind]
    if kind == "sweep":
        from .metrics import get_metric
        get_metric(metric)                      # a bad name fails before anything is drawn
        title, body = _sweep_page(folder, metric, budgets)
    else:
        title, body = builder(folder)
    page = _page(title, body)
    target = folder / REPORT_NAME
    return write_text_atomic(target, page)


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
.tablewrap{overflow:auto;max-width:100%;max-height:75vh;border:1px solid #e4e4e4;margin:8px 0}
.tablewrap table{margin:0} thead th{position:sticky;top:0;z-index:2}
table.sticky .k0,table.sticky .k1{position:sticky;background:#fff;z-index:1;box-sizing:border-box}
table.sticky .k0{left:0;width:96px;min-width:96px;max-width:96px}
table.sticky .k1{left:96px;width:170px;min-width:170px;max-width:170px;border-right:2px solid #ccc}
table.sticky th.k0,table.sticky th.k1{background:#f4f4f4;z-index:3}
table.budgets td{min-width:180px} table.sticky td{white-space:nowrap}
table.sticky td.k0,table.sticky td.k1{white-space:normal} tr.median th,tr.median td{background:#fff8e0}
.tie{color:#a0522d;font-weight:600} .none{color:#888} .warn{color:#a33;font-weight:600}
.gridrow{display:flex;flex-wrap:wrap;gap:10px} .gridcol{display:flex;flex-direction:column;gap:4px}
.noimg{display:flex;align-items:center;justify-content:center;color:#aaa;border:1px dashed #ccc;
aspect-ratio:16/9}
code{background:#f4f4f4;padding:0 3px} .note{color:#555;font-size:12px}
"""

_PAGE_JS = """
function claoGrid(b){document.querySelectorAll('#image-grid .grid-budget')
  .forEach(d => {d.hidden = d.dataset.budget !== b;});}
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
           table_id: str = "", sticky: int = 0) -> str:
    """A table in its own scrolling box; with `sticky` its first columns (at most 2) stay
    in view while it scrolls sideways, and its header while it scrolls down."""
    classes = [c for c, on in (("sortable", sortable), ("sticky", sticky)) if on]
    cls = f' class="{" ".join(classes)}"' if classes else ""
    tid = f' id="{table_id}"' if table_id else ""
    onclick = ' onclick="claoSort(this)"' if sortable else ""

    def key_cls(i):
        return f' class="k{i}"' if i < sticky else ""
    out = [f'<div class="tablewrap"><table{cls}{tid}><thead><tr>']
    out += [f"<th{key_cls(i)}{onclick}>{_esc(h)}</th>" for i, h in enumerate(head)]
    out.append("</tr></thead><tbody>")
    for row in rows:
        cells = []
        for i, v in enumerate(row):
            sort_key = f' data-v="{_esc(v)}"' if isinstance(v, (int, float)) and v is not None \
                and not isinstance(v, bool) else ""
            cells.append(f"<td{key_cls(i)}{sort_key}>"
                         f"{v if isinstance(v, _Raw) else _esc(_fmt(v))}</td>")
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


def _figure(folder: Path, name: str, caption: str, width: int | None = None) -> str:
    """An inlined thumbnail linking to the file; `width`: a plot's, shown at its own size
    up to `width` px rather than as a small thumbnail."""
    path = folder / name
    if not path.is_file():
        return ""
    if width is None:
        img = _img(path, caption)
    else:
        from PIL import Image as PILImage
        with PILImage.open(path) as im:
            w = min(width, im.width)
        img = (f'<img class="thumb" alt="{_esc(caption)}" src="{_thumbnail(path, w)}" '
               f'width="{w}">')
    return (f'<figure><a href="{_esc(name)}">{img}</a><figcaption>{_esc(caption)} '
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
    src = _read_json(folder / "error_sources.json") if (
        folder / "error_sources.json").is_file() else None
    if isinstance(src, dict) and src.get("vs_screen_ref"):
        vs, own = src["vs_screen_ref"], src.get("screen_ref_vs_reference") or {}
        out.append(f"<p><b>Where the error comes from.</b> Against the screen-space reference "
                   f"(<code>ao.ssrt</code> converged on this G-buffer, thickness = radius, one "
                   f"layer): MAE {_fmt(vs.get('mae'))}, bias {_fmt(vs.get('bias'))} (the "
                   f"technique's approximation). The screen-space reference against the "
                   f"ray-traced one: MAE {_fmt(own.get('mae'))}, bias {_fmt(own.get('bias'))} "
                   "(what the depth buffer does not hold). The two need not add up.</p>")
    row = "".join(_figure(folder, n, c) for n, c in (
        ("ao_error.png", "signed error, with colour bar"),
        ("ao_flip_error.png", "NVIDIA FLIP error map (perceptual, 0 to 1)"),
        ("compare.png", "reference, technique and error side by side")))
    shown |= {"ao_error.png", "ao_flip_error.png", "compare.png"}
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
    scenes = {k[3] for k in series}
    for (device, driver, graph, scene, node), rs in sorted(series.items()):
        rs = sorted(rs, key=lambda r: _pixels(r["size"]))
        med = [r.get("median_ms") for r in rs]
        lo = [r.get("median_ms_lo", m) for r, m in zip(rs, med)]
        hi = [r.get("median_ms_hi", m) for r, m in zip(rs, med)]
        # graph and device both: a legend of "shade · <CPU>" twice says nothing
        fig.add_scatter(
            x=[_pixels(r["size"]) for r in rs], y=med,
            error_y=dict(type="data", symmetric=False,
                         array=[h - m if h is not None and m is not None else 0
                                for h, m in zip(hi, med)],
                         arrayminus=[m - l if l is not None and m is not None else 0
                                     for l, m in zip(lo, med)], thickness=1, width=3),
            mode="lines+markers",
            name=f"{graph} · {node}{' (host)' if rs[0].get('clock') == 'host' else ''}"
                 f"{f' · {scene}' if len(scenes) > 1 else ''} · {device} {driver}".strip(),
            text=[f"{graph}/{scene} {_fmt(r['size'])}" for r in rs],
            hovertemplate="%{text}<br>%{x} px<br>%{y:.4g} ms<extra>%{fullData.name}</extra>")
    fig.update_layout(title="Median time against pixel count, per graph, stage and device "
                            "(bars: 95 % interval of the median)",
                      xaxis=dict(type="log", title="pixels (W×H)"),
                      yaxis=dict(type="log", title="median time per run, ms"), height=560,
                      legend=dict(orientation="h", y=-0.2))
    parts += ["<h2>Scaling</h2>", _figure_html(fig, "scaling")]
    if (folder / "scaling.png").is_file():
        parts.append(_figure(folder, "scaling.png", "scaling.png as written by clao bench"))
    head = ["graph", "node", "device", "driver", "scene", "size", "stage", "clock",
            "median ms", "95 % interval", "min ms", "max ms", "runs"]
    extra = sorted({k for r in rows for k in r} - {
        "device", "driver", "graph", "scene", "size", "node", "stage", "clock", "median_ms",
        "median_ms_lo", "median_ms_hi", "noisy", "min_ms", "max_ms", "runs", "platform"})
    parts.append("<h2>All rows</h2>")

    def interval(r):
        if r.get("median_ms_lo") is None:
            return "–"
        return _Raw(f"{r['median_ms_lo']:.4g}–{r['median_ms_hi']:.4g}"
                    + (' <span class="warn">noisy</span>' if r.get("noisy") else ""))
    parts.append(_table(head + extra, (
        [r.get("graph"), r.get("node"), r.get("device"), r.get("driver"), r.get("scene"),
         r.get("size"), r.get("stage"), r.get("clock"), r.get("median_ms"), interval(r),
         r.get("min_ms"), r.get("max_ms"), r.get("runs")] + [r.get(k) for k in extra]
        for r in rows), sortable=True, table_id="bench-table", sticky=2))
    return title, "".join(parts)


# ---------------------------------------------------------------------------------------------
# sweep folders

ERROR_KEYS = ("mae", "rmse", "rmse_corrected", "psnr", "ssim", "flip", "flip_image", "bias")


def _sweep_doc(folder: Path) -> dict:
    data = _read_json(folder / "sweep.json")
    rows = data.get("rows", data) if isinstance(data, dict) else data
    if not isinstance(rows, list):
        raise UserError(f"{folder / 'sweep.json'} holds no rows", file=str(folder / "sweep.json"),
                        fix="re-run `clao sweep`")
    return data if isinstance(data, dict) else {"rows": rows}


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


def _row_image(folder: Path, row: dict, kind: str) -> Path | None:
    rel = (row.get("images") or {}).get(kind)
    return folder / rel if rel and (folder / rel).is_file() else None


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


def _pareto_png(folder: Path, analysis, rows: list[dict]) -> str:
    """The PNG of this analysis's front: the sweep's own pareto.png when it draws the same
    front (its text chunk says what it draws), else one drawn now as pareto_<metric>.png."""
    from PIL import Image as PILImage

    from .plots import FRONT_KEY, front_metadata, pareto_plot
    want = front_metadata(analysis)
    own = folder / "pareto.png"
    if own.is_file():
        with PILImage.open(own) as img:
            if getattr(img, "text", {}).get(FRONT_KEY) == want:
                return "pareto.png"
    name = f"pareto_{analysis.metric.name}.png"
    pareto_plot(analysis, folder / name, scenes=sorted({str(r.get("scene")) for r in rows}))
    return name


def _sweep_page(folder: Path, metric: str | None = None,
                budgets: list[float] | None = None) -> tuple[str, str]:
    from .front import analyse
    from .metrics import get_metric

    doc = _sweep_doc(folder)
    rows = [r for r in doc["rows"] if isinstance(r, dict)]
    spec = doc.get("spec") or {}
    m = get_metric(metric if metric is not None else spec.get("metric"))
    budgets = budgets if budgets is not None else spec.get("budgets")
    if rows and not any(m.value(r) is not None for r in rows):
        raise UserError(f"{folder / 'sweep.json'}: no row has {m.name!r} (a sweep older than "
                        "that column?)", file=str(folder / "sweep.json"),
                        fix="re-run the sweep, or give another --metric")
    analysis = analyse([r for r in rows if _row_time(r) is not None and "device" in r
                        and "size" in r and "technique" in r], m, budgets)
    title = "clao sweep"
    scenes = sorted({str(r.get("scene")) for r in rows})
    parts = [f"<h1>{title}</h1>",
             f'<p class="meta">{len(rows)} rows; scenes {_esc(", ".join(scenes))}. Every plot, '
             f"front and budget below ranks by <b>{_esc(m.label)}</b> ({m.direction}) of "
             "<code>ao</code> against "
             + ("each imported frame's reference (the rows' <code>reference_stage</code>)"
                if any(r.get("reference_stage") in ("ao_truth", "ao.ssrt") for r in rows)
                else "the ray-traced reference") +
             " over mask pixels (means over "
             "scenes and cameras); time is the device time of every node after the G-buffer "
             "(median over runs, with its 95 % interval). Settings whose time and error "
             "intervals both overlap are <b>tied</b>: noise, not a ranking, separates them."
             "</p>"]
    from .imported import reference_note
    note = reference_note(rows)
    if note:
        parts.append(f'<p class="warn"><b>Reference:</b> {_esc(note)}</p>')
    noisy = sum(bool(r.get("time_noisy")) for r in rows)
    if noisy:
        parts.append(f'<p class="warn">The timing of {noisy} of {len(rows)} rows stayed '
                     "noisy (95 % interval wider than 10 % of the median after 30 runs): they "
                     "are drawn with their interval and tie with what it overlaps.</p>")
    if not analysis.panels:
        parts.append("<p>No row has both a time and an error.</p>")
        return title, "".join(parts)
    parts += ["<h2>What each time budget buys</h2>", _budget_table(analysis)]
    parts += ["<h2>The winners, side by side</h2>", _image_grid(folder, analysis, rows)]
    click = ("document.getElementById('{plot_id}').on('plotly_click', function(d){"
             "var u = d.points[0].customdata; if (u && u[0]) { window.open(u[0], '_blank'); }});")
    corner = "upper left" if m.higher_is_better else "lower left"
    parts += [f"<h2>{_esc(m.label)} against device time</h2>",
              f'<p class="note">{corner.capitalize()} is best. Bars: 95 % intervals of time '
              "and error. Ringed: the front, numbered as in pareto.png (a ring with a dot: on "
              "the front only because it is tied with a setting that beats it by noise). "
              "Triangles at the edge: off the scale, with their value. Dotted lines: the "
              "budgets. Hover for the parameters; click a point to open its images.</p>",
              _figure_html(_pareto_figure(folder, analysis), "pareto", post_script=click)]
    png = _pareto_png(folder, analysis, rows)
    parts.append(_figure(folder, png, f"{png}: the same front, as clao sweep draws it",
                         width=1240))
    parts += ["<h2>The front</h2>", _front_table(analysis)]
    parts.append(_attribution_section(rows, m))
    from .temporal_report import temporal_section
    parts += temporal_section(folder, rows, m, _figure_html, _esc)
    parts += ["<h2>All rows</h2>", _rows_table(folder, rows, m)]
    return title, "".join(parts)


def _attribution_section(rows: list[dict], m) -> str:
    """Where each technique's error comes from: per technique, the mean over its rows of
    its error against the screen-space reference (its own approximation: sampling, horizon
    assumptions) and of that reference's error against the ray-traced truth (what the depth
    buffer does not hold), as a two-part bar beside the error against truth."""
    import plotly.graph_objects as go
    vs_key, own_key = f"{m.name}_vs_screen_ref", f"screen_ref_{m.name}"
    groups: dict[str, list[dict]] = {}
    for r in rows:
        if r.get(vs_key) is not None and r.get(own_key) is not None:
            groups.setdefault(_row_technique(r), []).append(r)
    if not groups:
        return ""

    def mean(rs, key):
        vals = [float(r[key]) for r in rs if r.get(key) is not None]
        return sum(vals) / len(vals) if vals else None
    names = sorted(groups)
    approx = [mean(groups[n], vs_key) for n in names]
    depth = [mean(groups[n], own_key) for n in names]
    truth = [mean(groups[n], m.column) for n in names]
    fig = go.Figure()
    fig.add_bar(x=names, y=approx, name="approximation: against the screen-space reference",
                marker_color="#4c78a8")
    fig.add_bar(x=names, y=depth, name="depth buffer: screen-space reference against truth",
                marker_color="#f58518")
    fig.add_scatter(x=names, y=truth, mode="markers", name="against the ray-traced truth",
                    marker=dict(color="black", size=10, symbol="diamond"))
    # errors stack (two parts of one bar); scores where higher is better stand side by side
    fig.update_layout(barmode="group" if m.higher_is_better else "stack",
                      yaxis_title=m.label, height=420,
                      legend=dict(orientation="h", y=-0.25))
    body = [[n, len(groups[n]), t, a, d] for n, t, a, d in zip(names, truth, approx, depth)]
    return "".join([
        "<h2>Where the error comes from</h2>",
        f'<p class="note">Per technique, means over its rows of {_esc(m.label)}: against '
        "the screen-space reference (<code>ao.ssrt</code> converged on the same G-buffer: "
        "256 rays a pixel, steps of at most one pixel, thickness equal to the radius, one "
        "layer), the technique's own approximation error (sampling, horizon assumptions); "
        "and that reference against the ray-traced truth, what the depth buffer does not "
        "hold (hidden and off-screen surfaces, thickness). The bar stacks the two (for a "
        "score where higher is better they stand side by side); the diamond is the error "
        "against truth. <b>The two parts need not add up</b>: errors "
        "of opposite sign cancel, so a technique can even beat the screen-space reference "
        "against truth.</p>",
        _figure_html(fig, "attribution"),
        _table(["technique", "rows", f"{m.label} vs truth", f"{m.label} vs screen-space ref",
                f"screen-space ref {m.label} vs truth"], body)])


def _pick_html(p, m, budget_note: bool = True) -> str:
    from .front import format_value
    if p is None:
        return "–"
    if p.best is None:
        fast = (f" (fastest: {_esc(p.fastest.key)} at {p.fastest.time_ms:.3g} ms)"
                if p.fastest else "")
        return f'<span class="none">no setting fits {p.budget:g} ms{fast}</span>'

    def one(e):
        edge = (' <span class="note">(its time straddles the budget)</span>'
                if budget_note and e.time_lo <= p.budget < e.time_hi else "")
        noisy = ' <span class="note">noisy</span>' if e.noisy else ""
        return (f"<b>{_esc(e.key)}</b> — {e.time_ms:.3g} ms, {_esc(m.label)} "
                f"{_esc(format_value(e.value, m))}{noisy}{edge}")
    if p.is_tie:
        return '<span class="tie">tied:</span> ' + "<br>".join(one(e) for e in p.contenders)
    return one(p.best)


def _budget_table(analysis) -> str:
    m = analysis.metric
    median = analysis.median_budget()
    out = []
    for panel in analysis.panels:
        techs = panel.techniques
        head = "".join(f"<th>best {_esc(t)}</th>" for t in techs)
        body = []
        for b in analysis.budgets:
            cls = ' class="median"' if b == median else ""
            cells = "".join(f"<td>{_pick_html(panel.pick_at(b, t), m)}</td>" for t in techs)
            body.append(f'<tr{cls} data-budget="{b:g}"><th>{b:g} ms</th>'
                        f'<td class="overall">{_pick_html(panel.pick_at(b, "all"), m)}</td>'
                        f"{cells}</tr>")
        out.append(f"<p><b>{_esc(panel.device)}</b>, {_esc(panel.size)}</p>"
                   f'<div class="tablewrap"><table class="budgets"><thead><tr><th>budget</th>'
                   f"<th>best overall</th>{head}</tr></thead><tbody>{''.join(body)}</tbody>"
                   "</table></div>")
    given = "given with --budgets" if analysis.budgets_given else \
        "1, 2, 4, … ms up to the slowest setting; --budgets sets others"
    out.append(f'<p class="note">Budgets: {given}. A pick fits when its median time does; it '
               "is tied with every setting it cannot be told apart from, and with any whose "
               "time interval straddles the budget and that would beat it.</p>")
    return "".join(out)


def _grid_panel(analysis):
    """The panel the image grid shows: the first device at the sweep's largest size."""
    from .front import _pixels
    first_device = analysis.panels[0].device
    mine = [p for p in analysis.panels if p.device == first_device]
    return max(mine, key=lambda p: _pixels(p.size))


def _image_grid(folder: Path, analysis, rows: list[dict]) -> str:
    """Reference | each technique's pick at a budget (the median one; the reader picks
    another), as AO, signed error and FLIP maps, for the first scene and camera."""
    from .front import format_value
    m = analysis.metric
    panel = _grid_panel(analysis)
    in_panel = [r for r in rows if str(r.get("device")) == panel.device
                and str(r.get("size")) == panel.size]
    if not in_panel:
        return ""
    view = (in_panel[0].get("scene_file") or in_panel[0].get("scene"), in_panel[0].get("camera"))

    def row_of(entry):
        return next((r for r in entry.rows if (r.get("scene_file") or r.get("scene"),
                                               r.get("camera")) == view), None)
    images: dict[str, tuple[str, str]] = {}       # key → (file, data URI), each file once

    def key_of(path: Path | None) -> str:
        if path is None:
            return ""
        for have, (file, _) in images.items():
            if file == str(path):
                return have
        k = f"i{len(images)}"
        images[k] = (str(path), _thumbnail(path))
        return k

    techs = panel.techniques
    budgets = [b for b in analysis.budgets if any(
        panel.pick_at(b, t) and panel.pick_at(b, t).best for t in techs)]
    if not budgets:
        return "<p>No setting fits any budget.</p>"
    median = analysis.median_budget()
    chosen = median if median in budgets else budgets[len(budgets) // 2]
    ref_row = in_panel[0]
    ref_img = key_of(_row_image(folder, ref_row, "reference"))
    width = max(120, min(240, 1180 // (len(techs) + 1) - 12))
    sections = []
    for b in budgets:
        cols = [("reference (ray traced)", ref_img, "", "", "", "")]
        for t in techs:
            p = panel.pick_at(b, t)
            if p is None or p.best is None:
                cols.append((f"{t}: nothing fits {b:g} ms", "", "", "", "", t))
                continue
            e = p.best
            r = row_of(e)
            tie = (f"; tied with {', '.join(x.key for x in p.contenders[1:])}" if p.is_tie
                   else "")
            scale = (f"; error scale ±{r['error_image_limit']:.2g}"
                     if r and r.get("error_image_limit") else "")
            cap = (f"{e.key}: {e.time_ms:.3g} ms, {m.label} {format_value(e.value, m)}"
                   f"{tie}{scale}")
            cols.append((cap, key_of(_row_image(folder, r, "ao")) if r else "",
                         key_of(_row_image(folder, r, "error")) if r else "",
                         key_of(_row_image(folder, r, "flip")) if r else "",
                         _row_link(folder, r), t))
        cells = []
        for label, ao, err, flip, link, tech in cols:
            def img(k, alt):
                if not k:
                    return (f'<div class="noimg" style="width:{width}px">'
                            f'{"" if tech else "the reference itself"}</div>')
                return (f'<img class="thumb grid-img" data-key="{k}" alt="{_esc(alt)}" '
                        f'width="{width}" style="image-rendering:pixelated">')
            name = tech or "reference"
            cells.append(f'<figure class="gridcol" data-technique="{_esc(name)}">'
                         f'{img(ao, f"{name} AO")}{img(err, f"{name} signed error")}'
                         f'{img(flip, f"{name} FLIP")}<figcaption style="width:{width}px">'
                         f"{_esc(label)}{link}</figcaption></figure>")
        hidden = "" if b == chosen else " hidden"
        sections.append(f'<div class="grid-budget" data-budget="{b:g}"{hidden}>'
                        f'<div class="gridrow">{"".join(cells)}</div></div>')
    options = "".join(f'<option value="{b:g}"{" selected" if b == chosen else ""}>{b:g} ms'
                      f'{" (median)" if b == median else ""}</option>' for b in budgets)
    data = json.dumps({k: uri for k, (_, uri) in images.items()})
    scene = Path(str(view[0])).stem
    return (f'<p>{_esc(scene)}, camera {_esc(view[1])}, {_esc(panel.size)} on '
            f'{_esc(panel.device)}: each technique\'s best setting within '
            f'<select id="grid-budget" onchange="claoGrid(this.value)">{options}</select>. '
            f"Rows: AO; signed error against the reference (red too bright, blue too dark, "
            f"grey background); FLIP error map (black none, yellow most).</p>"
            f'<div id="image-grid">{"".join(sections)}</div>'
            f"<script>const CLAO_IMAGES = {data};"
            "document.querySelectorAll('img.grid-img').forEach(i => "
            "{i.src = CLAO_IMAGES[i.dataset.key];});</script>")


def _image_links(folder: Path, row: dict | None) -> str:
    """Links to a row's full-size images, each named by what it shows."""
    if row is None:
        return ""
    imgs = row.get("images") if isinstance(row.get("images"), dict) else {}
    return " ".join(f'<a href="{_esc(rel)}">{_esc(kind)}</a>' for kind, rel in imgs.items()
                    if (folder / str(rel)).is_file())


def _row_link(folder: Path, row: dict | None) -> str:
    links = _image_links(folder, row)
    return f" ({links})" if links else ""


def _plotly_axis(axis) -> dict:
    if axis.log:
        return dict(type="log", range=[math.log10(axis.lo), math.log10(axis.hi)],
                    tickvals=axis.ticks, ticktext=axis.labels)
    return dict(type="linear", range=[axis.lo, axis.hi], tickvals=axis.ticks,
                ticktext=axis.labels)


PALETTE = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2",
           "#7f7f7f", "#bcbd22", "#17becf"]       # matplotlib's tab10, as pareto.png
SYMBOLS = ["circle", "square", "diamond", "triangle-up", "triangle-down", "cross", "star",
           "x", "hexagon", "triangle-left", "triangle-right"]


def _pareto_figure(folder: Path, analysis):
    """The interactive twin of pareto.png, from the same analysis: per panel every setting
    with both intervals, the front's staircase, its settings ringed and numbered, outliers
    at the edge with their value, the budgets as dotted lines."""
    from plotly.subplots import make_subplots

    from .front import format_value, panel_view
    m = analysis.metric
    panels = analysis.panels
    cols = min(2, len(panels))
    nrows = (len(panels) + cols - 1) // cols
    fig = make_subplots(rows=nrows, cols=cols, subplot_titles=[
        f"{p.device} — {p.size}" for p in panels], horizontal_spacing=0.08,
        vertical_spacing=0.12)
    techniques = analysis.techniques
    for i, panel in enumerate(panels):
        r, c = i // cols + 1, i % cols + 1
        view = panel_view(panel, m, techniques)
        tax, vax, rank = view.time_axis, view.value_axis, view.offscale_rank
        for ti, tech, placed in view.series:
            colour = PALETTE[ti % 10]
            # the technique's markers on the scale, the off-scale ones apart (a legend shows
            # a trace's first marker), and a line through all of them
            for part, shown in ((False, True), (True, False)):
                sel = [(e, y, off) for e, y, off in placed if bool(off) == part]
                if not sel:
                    continue
                fig.add_scatter(
                    x=[e.time_ms for e, _, _ in sel], y=[y for _, y, _ in sel],
                    mode="markers", name=tech, legendgroup=tech,
                    showlegend=i == 0 and (shown or len(sel) == len(placed)),
                    marker=dict(size=13 if part else 9, color=colour,
                                symbol=[("triangle-up" if off == "high" else "triangle-down")
                                        if part else SYMBOLS[ti % len(SYMBOLS)]
                                        for _, _, off in sel]),
                    error_x=dict(type="data", symmetric=False,
                                 array=[e.time_hi - e.time_ms for e, _, _ in sel],
                                 arrayminus=[e.time_ms - e.time_lo for e, _, _ in sel],
                                 thickness=1, width=2),
                    error_y=dict(type="data", symmetric=False,
                                 array=[0 if part else e.value_hi - e.value for e, _, _ in sel],
                                 arrayminus=[0 if part else e.value - e.value_lo
                                             for e, _, _ in sel], thickness=1, width=2),
                    text=[_point_hover(e, m, off) for e, _, off in sel],
                    customdata=[[(_row_images(folder, e.rows[0]) or [""])[0], e.key,
                                 e.number or ""] for e, _, _ in sel],
                    meta={"role": "settings", "panel": f"{panel.device} — {panel.size}",
                          "technique": tech, "off_scale": part},
                    hovertemplate="%{text}<extra></extra>", row=r, col=c)
            fig.add_scatter(x=[e.time_ms for e, _, _ in placed], y=[y for _, y, _ in placed],
                            mode="lines", line=dict(color=colour, dash="dot", width=1),
                            legendgroup=tech, showlegend=False, hoverinfo="skip",
                            meta={"role": "line"}, row=r, col=c)
            for e, y, off in placed:
                if off:
                    k = rank[e.key]       # staggered, as in pareto.png
                    fig.add_annotation(x=math.log10(e.time_ms) if tax.log else e.time_ms, y=(
                        math.log10(y) if vax.log else y), text=f"{format_value(e.value, m)} "
                        "(off scale)", showarrow=False, xanchor="left", xshift=8,
                        yshift=-(12 * (k % 3)) if off == "high" else 12 * (k % 3),
                        font=dict(size=10, color=colour), row=r, col=c)
        strict = sorted((e for e in panel.front if e.strict), key=lambda e: e.time_ms)
        if strict:
            ys = [vax.place(e.value)[0] for e in strict]
            fig.add_scatter(x=[e.time_ms for e in strict] + [tax.hi], y=ys + ys[-1:],
                            mode="lines", name="Pareto front", legendgroup="front",
                            showlegend=i == 0, line=dict(color="black", shape="hv", width=1.5),
                            hoverinfo="skip", row=r, col=c)
        front = panel.front
        fig.add_scatter(
            x=[e.time_ms for e in front], y=[vax.place(e.value)[0] for e in front],
            mode="markers+text", name="front (numbered)", legendgroup="front",
            showlegend=i == 0, text=[str(e.number) for e in front],
            textposition="top right", textfont=dict(size=12, color="black"),
            marker=dict(size=20, color="black", line=dict(width=1.5),
                        symbol=["circle-open" if e.strict else "circle-open-dot"
                                for e in front]),
            customdata=[[(_row_images(folder, e.rows[0]) or [""])[0], e.key, e.number]
                        for e in front],
            hovertext=[_point_hover(e, m, "") for e in front],
            hovertemplate="%{hovertext}<extra>front</extra>",
            meta={"role": "front", "panel": f"{panel.device} — {panel.size}",
                  "keys": [e.key for e in front],
                  "tied_with": [e.tied_with for e in front]}, row=r, col=c)
        for b in analysis.budgets:
            if tax.lo < b < tax.hi:
                fig.add_vline(x=b, line=dict(color="#999", dash="dot", width=1), row=r, col=c)
                # an annotation of its own: add_vline's places log-axis labels wrongly
                xref = fig.get_subplot(r, c).xaxis.plotly_name.replace("axis", "")
                yref = fig.get_subplot(r, c).yaxis.plotly_name.replace("axis", "")
                fig.add_annotation(x=math.log10(b) if tax.log else b, y=1, xref=xref,
                                   yref=f"{yref} domain", text=f"{b:g} ms", showarrow=False,
                                   xanchor="left", yanchor="top", xshift=2,
                                   font=dict(size=10, color="#777"))
        fig.update_xaxes(title_text="device time after the G-buffer, ms (95 % interval)",
                         **_plotly_axis(tax), row=r, col=c)
        fig.update_yaxes(title_text=f"{m.label} ({m.direction})", **_plotly_axis(vax),
                         row=r, col=c)
    fig.update_layout(height=560 * nrows, legend=dict(orientation="h", y=-0.18),
                      margin=dict(t=60))
    return fig


def _point_hover(e, m, off: str) -> str:
    from .front import format_value
    bits = [f"<b>{html.escape(e.technique)}</b> · {html.escape(e.setting)}",
            f"{html.escape(e.device)}, {html.escape(e.size)}, {len(e.rows)} view(s)",
            f"time {e.time_ms:.4g} ms [{e.time_lo:.4g}–{e.time_hi:.4g}]"
            + (" — noisy" if e.noisy else ""),
            f"{html.escape(m.label)} {format_value(e.value, m)}"
            + (f" [{format_value(e.value_lo, m)}–{format_value(e.value_hi, m)}]"
               if e.value_lo != e.value_hi else "") + (" — off the scale" if off else "")]
    bits += [f"{html.escape(k)} = {html.escape(_fmt(v))}" for k, v in e.params.items()]
    if e.number:
        bits.append(f"front #{e.number}" + (f", tied with {html.escape(', '.join(e.tied_with))}"
                                            if e.tied_with else ""))
    return "<br>".join(bits)


def _front_table(analysis) -> str:
    from .front import format_value
    m = analysis.metric
    out = []
    for panel in analysis.panels:
        body = []
        for e in panel.front:
            v = format_value(e.value, m)
            if e.value_lo != e.value_hi:
                v += f" [{format_value(e.value_lo, m)}–{format_value(e.value_hi, m)}]"
            body.append([e.number, e.technique, e.setting,
                         _Raw(f"{e.time_ms:.3g} [{e.time_lo:.3g}–{e.time_hi:.3g}]"), _Raw(_esc(v)),
                         ", ".join(e.tied_with) or "—", "noisy" if e.noisy else "ok"])
        out.append(f"<p><b>{_esc(panel.device)}</b>, {_esc(panel.size)}</p>")
        out.append(_table(["#", "technique", "setting", "ms [95 %]", m.label, "tied with",
                           "timing"], body, table_id=f"front-{len(out)}"))
    return "".join(out)


def _rows_table(folder: Path, rows: list[dict], m) -> str:
    """Every row. Columns every row shares go into the caption; technique and setting stay
    in view while the table scrolls in its own box."""
    from .front import setting_label
    shared = {}
    for key, label in (("device", "device"), ("size", "size"), ("scene", "scene"),
                       ("camera", "camera")):
        values = {str(r.get(key)) for r in rows}
        if len(values) == 1:
            shared[key] = next(iter(values))
    varying = [k for k in ("scene", "camera", "size", "device") if k not in shared]
    errors = [k for k in ERROR_KEYS if any(r.get(k) is not None for r in rows)]
    errors.sort(key=lambda k: k != m.column)            # the ranking metric first
    head = ["technique", "setting"] + varying + ["ms", "ms 95 %", "runs", "timing"] + \
        errors + ["images"]
    body = []
    for r in rows:
        lo, hi = r.get("time_ms_lo"), r.get("time_ms_hi")
        timing = ("noisy" if r.get("time_noisy") else "ok") + (
            ", re-measured" if r.get("remeasured") else "")
        body.append([_row_technique(r), setting_label(r)] + [r.get(k) for k in varying]
                    + [_row_time(r), _Raw(f"{lo:.3g}–{hi:.3g}") if lo is not None and
                       hi is not None else "–", r.get("runs"), timing]
                    + [r.get(k) for k in errors]
                    + [_Raw(_image_links(folder, r))])
    caption = "; ".join(f"{k} {_esc(v)}" for k, v in shared.items())
    return (f'<p class="note">All rows: {caption}.</p>' if caption else "") + _table(
        head, body, sortable=True, table_id="sweep-table", sticky=2)


# ---------------------------------------------------------------------------------------------
# tune folders

def _tune_page(folder: Path) -> tuple[str, str]:
    """The tune page, read from tune.json alone (trials.csv and best.yaml are written from
    the same record, so the page cannot disagree with them)."""
    import plotly.graph_objects as go

    from .metrics import METRIC_TABLE
    summary = _read_json(folder / "tune.json")
    name = str(summary.get("metric", "mae")).lower()
    metric = METRIC_TABLE[name].label if name in METRIC_TABLE else name.upper()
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

