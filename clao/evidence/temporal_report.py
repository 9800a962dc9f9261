"""The sweep report's section for frame sequences (rows with `frames` > 1): error against
per-frame device time with flicker (still cameras) or temporal instability (moving ones)
as each point's colour, the convergence curves (MAE per frame), and a side-by-side playback
of technique and truth for each sequence (`images/<id>_playback.gif`)."""
from __future__ import annotations

import base64
from pathlib import Path

INLINE_GIF_BYTES = 2_000_000     # playbacks up to this size are inlined, larger ones linked


def sequence_rows(rows: list[dict]) -> list[dict]:
    return [r for r in rows if int(r.get("frames") or 1) > 1]


def _label(r: dict) -> str:
    params = ", ".join(f"{k}={v}" for k, v in sorted((r.get("params") or {}).items()))
    return f"{r.get('technique')}" + (f" · {params}" if params else "") + \
        f" · {r.get('frames')} frames"


def temporal_section(folder: Path, rows: list[dict], metric, figure_html, esc) -> list[str]:
    """HTML parts (headings, figures, playbacks) for the sequence rows; [] without any.
    `figure_html(fig, div_id)` and `esc(text)` are the report's own helpers."""
    import plotly.graph_objects as go

    seq = sequence_rows(rows)
    if not seq:
        return []
    parts = ["<h2>Frame sequences: error, cost and flicker</h2>",
             '<p class="note">Each point is a sequence: its last frame\'s '
             f"{esc(metric.label)} against the median per-frame device time (frames 1 on). "
             "Colour: flicker on a still camera (each pixel's temporal standard deviation of "
             "AO, averaged over the mask), temporal instability on a moving one (frame-to-"
             "frame change along the true motion, minus truth's). Hover for ghosting (the "
             "error over pixels disoccluded within the last 4 frames).</p>"]
    fig = go.Figure()
    for still, name, key in ((True, "still camera: flicker", "flicker"),
                             (False, "moving camera: temporal instability",
                              "temporal_instability")):
        pts = [r for r in seq if bool(r.get("camera_still")) == still
               and metric.value(r) is not None and r.get("time_ms") is not None]
        if not pts:
            continue
        colour = [r.get(key) if r.get(key) is not None else 0.0 for r in pts]
        fig.add_trace(go.Scatter(
            x=[r["time_ms"] for r in pts], y=[metric.value(r) for r in pts], mode="markers",
            name=name, marker=dict(size=12, color=colour, colorscale="Viridis",
                                   symbol="circle" if still else "diamond", showscale=True,
                                   colorbar=dict(title=key, x=1.02 if still else 1.15)),
            text=[f"{_label(r)}<br>{key}: {r.get(key)}<br>ghosting: {r.get('ghosting')}"
                  for r in pts], hoverinfo="text+x+y"))
    fig.update_layout(xaxis_title="device ms per frame", yaxis_title=metric.label,
                      height=460)
    parts.append(figure_html(fig, "temporal_front"))
    curves = go.Figure()
    for r in seq:
        ys = r.get("mae_frames") or []
        curves.add_trace(go.Scatter(x=list(range(len(ys))), y=ys, mode="lines+markers",
                                    name=_label(r)))
    curves.update_layout(xaxis_title="frame", yaxis_title="MAE", height=420)
    parts += ["<h2>Convergence: MAE per frame</h2>", figure_html(curves, "convergence")]
    parts.append("<h2>Playback: technique | truth</h2>")
    for r in seq:
        rel = (r.get("images") or {}).get("playback")
        path = Path(folder) / rel if rel else None
        if path is None or not path.is_file():
            continue
        data = path.read_bytes()
        src = ("data:image/gif;base64," + base64.b64encode(data).decode("ascii")
               if len(data) <= INLINE_GIF_BYTES else rel)
        parts.append(f'<figure><a href="{esc(rel)}"><img class="thumb" alt="playback" '
                     f'src="{src}" style="image-rendering:pixelated;min-width:320px"></a>'
                     f"<figcaption>{esc(_label(r))}: left the technique, right the "
                     f"ray-traced reference (<a href=\"{esc(rel)}\">{esc(rel)}</a>)"
                     "</figcaption></figure>")
    return parts
