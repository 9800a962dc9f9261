"""The one reading of a sweep: its settings, their Pareto front and what each time budget
buys, under one metric. `sweep.md`, `pareto.png`, the report's plot and its budget list all
draw from `analyse(rows, metric, budgets)`, so they cannot disagree.

An *entry* is one setting of one technique on one device at one size: the mean of its rows
over scenes and cameras (views). Its time interval is the mean of its rows' 95 % intervals
of the median; its error interval is a 95 % bootstrap interval of the mean over its views
(one view: a point, since a render's error does not change from run to run).

Two entries are *tied* when their time intervals overlap and their errors cannot be told
apart: the bootstrap interval of their paired difference over the views they share holds
0 (every setting is measured on the same views, and a hard view is hard for all, so the
difference view by view is what separates them); entries without common views compare
their error intervals. An entry is on the front when no other entry beats it in both time
and error without being tied with it, so noise never ranks two settings.

For a budget, the pick is the best error among the entries whose median time fits. It is
*tied* with every entry that is tied with it, and with every entry whose time interval
straddles the budget and whose error is better than the best of those surely inside: a
repeat of the sweep could pick any of them. A tie is listed in error order (errors repeat
exactly; times do not).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .intervals import mean_interval, paired_difference_interval, seed_of
from .metrics import Metric, get_metric


def setting_label(row: dict) -> str:
    """A row's grid values, `param=value` (`node.param=value` where two nodes share a
    parameter name), or "defaults"."""
    params = row.get("params") or {}
    names = [k.split(".", 1)[-1] for k in params]
    return ", ".join(f"{k.split('.', 1)[-1] if names.count(k.split('.', 1)[-1]) == 1 else k}"
                     f"={v}" for k, v in sorted(params.items())) or "defaults"


def _pixels(size: str) -> int:
    try:
        w, h = str(size).split("x")
        return int(w) * int(h)
    except ValueError:
        return 0


@dataclass
class Entry:
    device: str
    size: str
    technique: str
    setting: str
    params: dict
    rows: list
    time_ms: float
    time_lo: float
    time_hi: float
    value: float | None
    value_lo: float | None
    value_hi: float | None
    views: dict                   # (scene, camera) → value
    noisy: bool
    on_front: bool = False
    strict: bool = False          # on the front by point values alone
    number: int | None = None     # 1, 2, ... along the front, by time
    tied_with: list = field(default_factory=list)

    @property
    def key(self) -> str:
        """What a reader calls it: the technique and its setting."""
        return f"{self.technique} · {self.setting}"

    def fits(self, budget: float) -> bool:
        return self.time_ms <= budget


def _view(row: dict) -> tuple:
    return (str(row.get("scene_file") or row.get("scene")), int(row.get("camera") or 0))


def _entry(rows: list[dict], metric: Metric) -> Entry:
    first = rows[0]
    times = [float(r["time_ms"]) for r in rows]
    los = [float(r.get("time_ms_lo", r["time_ms"])) for r in rows]
    his = [float(r.get("time_ms_hi", r["time_ms"])) for r in rows]
    views = {}
    for r in rows:
        v = metric.value(r)
        if v is not None:
            views[_view(r)] = v
    value = lo = hi = None
    if views and len(views) == len(rows):
        vals = list(views.values())
        if all(math.isfinite(v) for v in vals):
            key = f"{first['device']}|{first['size']}|{first['technique']}|{setting_label(first)}"
            value, lo, hi = mean_interval(vals, seed_of(key))
        else:                           # an infinite PSNR: the mean is infinite
            value = lo = hi = float(np.mean(vals))
    return Entry(device=str(first["device"]), size=str(first["size"]),
                 technique=str(first["technique"]), setting=setting_label(first),
                 params=dict(first.get("params") or {}), rows=rows,
                 time_ms=float(np.mean(times)), time_lo=float(np.mean(los)),
                 time_hi=float(np.mean(his)), value=value, value_lo=lo, value_hi=hi,
                 views=views, noisy=any(bool(r.get("time_noisy")) for r in rows))


def entries(rows: list[dict], metric: Metric) -> list[Entry]:
    """One entry per (device, size, technique, setting), rows with a time only."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        if r.get("time_ms") is None:
            continue
        groups.setdefault((str(r["device"]), str(r["size"]), str(r["technique"]),
                           setting_label(r)), []).append(r)
    return [_entry(rs, metric) for rs in groups.values()]


def times_overlap(a: Entry, b: Entry) -> bool:
    return a.time_lo <= b.time_hi and b.time_lo <= a.time_hi


def errors_overlap(a: Entry, b: Entry) -> bool:
    if a.value is None or b.value is None:
        return False
    shared = sorted(set(a.views) & set(b.views))
    finite = all(math.isfinite(x.views[v]) for x in (a, b) for v in shared)
    if len(shared) >= 2 and shared == sorted(a.views) == sorted(b.views) and finite:
        lo, hi = paired_difference_interval([a.views[v] for v in shared],
                                            [b.views[v] for v in shared],
                                            seed_of("|".join(sorted((a.key, b.key)))))
        return lo <= 0.0 <= hi
    return a.value_lo <= b.value_hi and b.value_lo <= a.value_hi


def tied(a: Entry, b: Entry) -> bool:
    """Neither time nor error tells `a` and `b` apart."""
    return times_overlap(a, b) and errors_overlap(a, b)


def _order(metric: Metric):
    return lambda e: (metric.oriented(e.value), e.time_ms, e.key)


def _point_dominates(a: Entry, b: Entry, metric: Metric) -> bool:
    va, vb = metric.oriented(a.value), metric.oriented(b.value)
    return a.time_ms <= b.time_ms and va <= vb and (a.time_ms < b.time_ms or va < vb)


def mark_front(panel_entries: list[Entry], metric: Metric) -> list[Entry]:
    """Set `on_front`, `strict`, `number` and `tied_with` on the entries of one panel;
    return the front in order of time."""
    cand = [e for e in panel_entries if e.value is not None]
    for e in panel_entries:
        e.on_front = e.strict = False
        e.number, e.tied_with = None, []
    for b in cand:
        beaten = [a for a in cand if a is not b and _point_dominates(a, b, metric)]
        b.strict = not beaten
        b.on_front = all(tied(a, b) for a in beaten)
    front = sorted((e for e in cand if e.on_front),
                   key=lambda e: (e.time_ms, metric.oriented(e.value), e.key))
    for i, e in enumerate(front, start=1):
        e.number = i
        e.tied_with = sorted((o.key for o in front if o is not e and tied(e, o)))
    return front


@dataclass
class Pick:
    """What a budget buys within a scope (every technique, or one)."""
    budget: float
    scope: str                       # "all" or a technique
    contenders: list                 # Entries, best first; more than one: a tie
    fastest: Entry | None = None     # where nothing fits: the fastest there is

    @property
    def best(self) -> Entry | None:
        return self.contenders[0] if self.contenders else None

    @property
    def is_tie(self) -> bool:
        return len(self.contenders) > 1


def pick(candidates: list[Entry], budget: float, metric: Metric, scope: str = "all") -> Pick:
    """The best error within `budget`, with every entry a repeat could pick instead."""
    usable = [e for e in candidates if e.value is not None]
    fits = [e for e in usable if e.fits(budget)]
    if not fits:
        fastest = min(usable, key=lambda e: (e.time_ms, e.key)) if usable else None
        return Pick(budget, scope, [], fastest)
    order = _order(metric)
    best = min(fits, key=order)
    sure = [e for e in usable if e.time_hi <= budget]
    best_sure = min(sure, key=order) if sure else None
    contenders = {id(best): best}
    for e in usable:
        maybe = e.time_lo <= budget < e.time_hi
        if maybe and (best_sure is None or order(e) < order(best_sure)):
            contenders[id(e)] = e            # may or may not fit on a repeat
        elif e.fits(budget) and e is not best and tied(e, best):
            contenders[id(e)] = e
    if best_sure is not None and best_sure is not best and any(
            e.time_lo <= budget < e.time_hi for e in contenders.values()):
        contenders[id(best_sure)] = best_sure  # what wins if those fall outside
    return Pick(budget, scope, sorted(contenders.values(), key=order))


def default_budgets(rows: list[dict]) -> list[float]:
    """1, 2, 4, 8, … ms, up to the first that the slowest row fits."""
    times = [float(r["time_ms"]) for r in rows if r.get("time_ms") is not None]
    slowest = max(times) if times else 1.0
    out, b = [1.0], 1.0
    while b < slowest:
        b *= 2
        out.append(b)
    return out


def parse_budgets(text: str, source: str = "--budgets") -> list[float]:
    """`MS,MS,...` → sorted distinct positive budgets; anything else is a user's mistake."""
    from ..errors import UserError
    values = []
    for part in str(text).split(","):
        part = part.strip().lower().removesuffix("ms").strip()
        try:
            v = float(part)
        except ValueError:
            v = float("nan")
        if not (math.isfinite(v) and v > 0):
            raise UserError(f"{source} {text!r}: {part!r} is not a time in ms",
                            fix="give positive milliseconds, e.g. --budgets 1,2,4,8.3")
        values.append(v)
    return sorted(set(values))


@dataclass
class Panel:
    device: str
    size: str
    entries: list
    front: list
    picks: list                       # Pick per (budget, scope), budgets in order

    def picks_for(self, scope: str) -> list[Pick]:
        return [p for p in self.picks if p.scope == scope]

    def pick_at(self, budget: float, scope: str) -> Pick | None:
        return next((p for p in self.picks if p.scope == scope and p.budget == budget), None)

    @property
    def techniques(self) -> list[str]:
        return sorted({e.technique for e in self.entries})


@dataclass
class Analysis:
    metric: Metric
    budgets: list
    panels: list
    budgets_given: bool = False

    @property
    def techniques(self) -> list[str]:
        return sorted({e.technique for p in self.panels for e in p.entries})

    def median_budget(self) -> float | None:
        """The middle of the budgets that some setting meets (else of all)."""
        met = [b for b in self.budgets if any(p.pick_at(b, "all") and p.pick_at(b, "all").best
                                              for p in self.panels)]
        pool = met or self.budgets
        return pool[len(pool) // 2] if pool else None

    def to_json(self) -> dict:
        def ent(e: Entry) -> dict:
            return {"key": e.key, "technique": e.technique, "setting": e.setting,
                    "time_ms": e.time_ms, "time_ms_lo": e.time_lo, "time_ms_hi": e.time_hi,
                    "value": e.value, "value_lo": e.value_lo, "value_hi": e.value_hi,
                    "noisy": e.noisy, "number": e.number, "tied_with": e.tied_with,
                    "rows": [r["id"] for r in e.rows if "id" in r]}

        def pk(p: Pick) -> dict:
            return {"budget_ms": p.budget, "scope": p.scope,
                    "contenders": [e.key for e in p.contenders], "tied": p.is_tie,
                    "fastest": p.fastest.key if p.fastest else None,
                    "fastest_ms": p.fastest.time_ms if p.fastest else None}
        return {"metric": self.metric.name, "label": self.metric.label,
                "higher_is_better": self.metric.higher_is_better, "budgets_ms": self.budgets,
                "panels": [{"device": p.device, "size": p.size,
                            "front": [ent(e) for e in p.front],
                            "picks": [pk(x) for x in p.picks]} for p in self.panels]}


def analyse(rows: list[dict], metric: Metric | str | None = None,
            budgets: list[float] | None = None) -> Analysis:
    """Entries, front and budget picks of every (device, size) panel, under `metric`."""
    metric = metric if isinstance(metric, Metric) else get_metric(metric)
    given = budgets is not None
    budgets = sorted(set(float(b) for b in budgets)) if given else default_budgets(rows)
    every = entries(rows, metric)
    panels = []
    for device, size in sorted({(e.device, e.size) for e in every},
                               key=lambda k: (k[0], _pixels(k[1]), k[1])):
        mine = [e for e in every if e.device == device and e.size == size]
        front = mark_front(mine, metric)
        picks = []
        for b in budgets:
            picks.append(pick(mine, b, metric, "all"))
            for tech in sorted({e.technique for e in mine}):
                picks.append(pick([e for e in mine if e.technique == tech], b, metric, tech))
        panels.append(Panel(device, size, sorted(mine, key=lambda e: (e.technique, e.time_ms)),
                            front, picks))
    return Analysis(metric, budgets, panels, given)


# ---- axes a person can read --------------------------------------------------------------
@dataclass
class Axis:
    log: bool
    lo: float
    hi: float
    ticks: list                      # positions; labels are `tick_label` of each
    clipped_low: float | None = None     # values below this are drawn at the edge
    clipped_high: float | None = None

    def place(self, v: float) -> tuple[float, str]:
        """Where a value is drawn and whether it is off the scale ("low", "high" or ""):
        off-scale values sit just inside the edge."""
        if self.clipped_high is not None and v > self.clipped_high:
            return (self.hi / 10 ** (0.03 * math.log10(self.hi / self.lo)) if self.log
                    else self.hi - 0.03 * (self.hi - self.lo)), "high"
        if self.clipped_low is not None and v < self.clipped_low:
            return (self.lo * 10 ** (0.03 * math.log10(self.hi / self.lo)) if self.log
                    else self.lo + 0.03 * (self.hi - self.lo)), "low"
        return v, ""

    @property
    def labels(self) -> list[str]:
        return [tick_label(t) for t in self.ticks]


def tick_label(v: float) -> str:
    """Plain numbers: 0.002, 0.05, 3, 20, 1500 (never 2×10⁰)."""
    if v == 0:
        return "0"
    digits = max(0, -int(math.floor(math.log10(abs(v)))) + 1) if abs(v) < 1 else 0
    text = f"{v:.{digits}f}".rstrip("0").rstrip(".") if digits else f"{v:.0f}"
    return text if float(text) == float(f"{v:.3g}") else f"{v:.3g}"


def log_ticks(lo: float, hi: float) -> list[float]:
    """1-2-5 ticks across [lo, hi] (1-2-3-5, then 1-2-…-9 where that gives fewer than
    three)."""
    for subs in ((1, 2, 5), (1, 2, 3, 5), (1, 2, 3, 4, 5, 6, 7, 8, 9)):
        ticks = []
        for k in range(int(math.floor(math.log10(lo))) - 1, int(math.ceil(math.log10(hi))) + 1):
            for s in subs:
                t = s * 10.0 ** k
                if lo <= t * (1 + 1e-9) and t <= hi * (1 + 1e-9):
                    ticks.append(float(f"{t:.6g}"))
        if len(ticks) >= 3:
            return ticks
    return ticks


def _linear_ticks(lo: float, hi: float) -> list[float]:
    span = hi - lo
    if not span > 0:
        return [lo]
    raw = span / 5
    mag = 10 ** math.floor(math.log10(raw))
    step = next(s * mag for s in (1, 2, 2.5, 5, 10) if s * mag >= raw)
    start = math.ceil(lo / step) * step
    return [float(f"{start + i * step:.10g}") for i in range(int((hi - start) / step + 1e-9) + 1)]


OUTLIER_Z = 5.0          # robust z (median and MAD) beyond which a value is off the scale
LOG_SPAN = 10.0          # a positive axis spanning more than this ratio goes log


def value_axis(points: list[tuple[float, float, float]], metric: Metric) -> Axis:
    """The error axis for (lo, value, hi) points. Outliers, far from the rest by a robust
    measure (median and median absolute deviation, in log terms for a positive metric, so
    that a quarter of the points being bad cannot hide them), are drawn at the edge with
    their value instead of stretching the axis; the rest go on a log axis where a positive
    lower-is-better metric spans more than `LOG_SPAN`, else a linear one."""
    pts = [(lo, v, hi) for lo, v, hi in points if v is not None and math.isfinite(v)]
    if not pts:
        return Axis(False, 0.0, 1.0, [0.0, 0.5, 1.0])
    vals = np.array([v for _, v, _ in pts])
    positive = bool(np.all(vals > 0)) and not metric.higher_is_better
    s = np.log10(vals) if positive else vals
    keep = np.ones(len(vals), bool)
    if len(vals) >= 5:
        med = np.median(s)
        mad = 1.4826 * np.median(np.abs(s - med))
        if mad > 0:
            keep = np.abs(s - med) <= OUTLIER_Z * mad
    kept = [p for p, k in zip(pts, keep) if k]
    lo = min(min(p[0] if p[0] is not None else p[1], p[1]) for p in kept)
    hi = max(max(p[2] if p[2] is not None else p[1], p[1]) for p in kept)
    # an outlier just beyond the others' range (their intervals included) costs little
    # room: take it in rather than mark it
    f = (lambda x: math.log10(max(x, 1e-12))) if positive else (lambda x: x)
    for v in sorted(v for v in vals if v > hi):
        if f(v) - f(hi) <= 0.25 * (f(hi) - f(lo)):
            hi = float(v)
    for v in sorted((v for v in vals if v < lo), reverse=True):
        if f(lo) - f(v) <= 0.25 * (f(hi) - f(lo)):
            lo = float(v)
    clipped_high = hi if np.any(vals > hi) else None
    clipped_low = lo if np.any(vals < lo) else None
    kv = vals[(vals >= lo) & (vals <= hi)]
    log = positive and kv.max() / kv.min() > LOG_SPAN
    if log:
        lo = max(lo, kv.min() * 0.5, 1e-12)
        pad = (math.log10(hi) - math.log10(lo)) * 0.08 or 0.1
        lo, hi = 10 ** (math.log10(lo) - pad), 10 ** (math.log10(hi) + pad * (
            2.5 if clipped_high is not None else 1))
        return Axis(True, lo, hi, log_ticks(lo, hi), clipped_low, clipped_high)
    span = hi - lo
    pad = span * 0.08 or abs(hi) * 0.05 or 0.05
    # room at the edge for the off-scale markers
    lo = lo - pad * (2.5 if clipped_low is not None else 1)
    hi = hi + pad * (2.5 if clipped_high is not None else 1)
    if not metric.higher_is_better and float(vals.min()) >= 0:
        lo = max(lo, 0.0)
    return Axis(False, lo, hi, _linear_ticks(lo, hi), clipped_low, clipped_high)


def time_axis(points: list[tuple[float, float, float]]) -> Axis:
    """Device time: log once the times span more than 5×, ticks at 1-2-5."""
    vals = [v for lo, v, hi in points if v is not None and v > 0]
    if not vals:
        return Axis(False, 0.0, 1.0, [0.0, 0.5, 1.0])
    lo = min([p[0] for p in points if p[0] and p[0] > 0] + vals)
    hi = max([p[2] for p in points if p[2]] + vals)
    if hi / lo > 5:
        pad = (math.log10(hi) - math.log10(lo)) * 0.06
        lo, hi = 10 ** (math.log10(lo) - pad), 10 ** (math.log10(hi) + pad)
        return Axis(True, lo, hi, log_ticks(lo, hi))
    pad = (hi - lo) * 0.08 or hi * 0.05
    lo, hi = max(0.0, lo - pad), hi + pad
    return Axis(False, lo, hi, _linear_ticks(lo, hi))


@dataclass
class PanelView:
    """What both plots (pareto.png and the report's) draw of one panel: the settings that
    have a value, the two axes, the stagger rank of each off-scale setting's label (by
    time), and each technique's settings in time order with their place on the value
    axis, `[(technique index, technique, [(entry, y, off-scale side or None)])]`."""
    points: list
    time_axis: Axis
    value_axis: Axis
    offscale_rank: dict
    series: list


def panel_view(panel: Panel, metric: Metric, techniques: list[str]) -> PanelView:
    pts = [e for e in panel.entries if e.value is not None]
    vax = value_axis([(e.value_lo, e.value, e.value_hi) for e in pts], metric)
    off = sorted((e for e in pts if vax.place(e.value)[1]), key=lambda e: e.time_ms)
    series = []
    for i, tech in enumerate(techniques):
        mine = sorted((e for e in pts if e.technique == tech), key=lambda e: e.time_ms)
        if mine:
            series.append((i, tech, [(e, *vax.place(e.value)) for e in mine]))
    return PanelView(pts, time_axis([(e.time_lo, e.time_ms, e.time_hi) for e in pts]), vax,
                     {e.key: k for k, e in enumerate(off)}, series)


def format_value(v: float | None, metric: Metric) -> str:
    if v is None:
        return "—"
    if math.isinf(v):
        return "∞"
    return f"{v:.2f}" if metric.name == "psnr" else f"{v:.4g}"
