"""The error measures a sweep, a report or a tune can rank by: each one's row column,
whether higher is better, and the label plots and tables name it by. Standard library
only, so that the command line's parser knows the names without loading numpy."""
from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Metric:
    name: str                 # what --metric takes
    column: str               # the sweep row's key
    higher_is_better: bool
    label: str                # what plots, tables and summaries call it

    def better(self, a: float, b: float) -> bool:
        """Whether `a` is strictly better than `b`."""
        return a > b if self.higher_is_better else a < b

    def oriented(self, value: float) -> float:
        """`value` turned so that lower is better (to sort and compare by)."""
        return -value if self.higher_is_better else value

    @property
    def direction(self) -> str:
        return "higher is better" if self.higher_is_better else "lower is better"

    def value(self, row: dict) -> float | None:
        """The row's value of this metric, None where it has none. PSNR of a row identical
        to the reference is stored as null: it is infinite, the best there is."""
        v = row.get(self.column)
        if v is None:
            if self.name == "psnr" and row.get("rmse") == 0 and row.get("mask_pixels"):
                return math.inf
            return None
        try:
            v = float(v)              # JSON keeps inf as "inf"
        except (TypeError, ValueError):
            return None
        return None if math.isnan(v) else v


METRIC_TABLE = {m.name: m for m in (
    Metric("mae", "mae", False, "MAE"),
    Metric("rmse", "rmse", False, "RMSE"),
    Metric("psnr", "psnr", True, "PSNR (dB)"),
    Metric("ssim", "ssim", True, "SSIM"),
    Metric("flip", "flip", False, "FLIP"),
)}
DEFAULT_METRIC = "mae"


def get_metric(name: str | None, source: str = "--metric") -> Metric:
    """The table's entry for `name` (None: the default); an unknown name is a user's
    mistake (exit 2) naming the choices."""
    from ..errors import UserError
    from ..yamlio import did_you_mean
    key = DEFAULT_METRIC if name is None else str(name).strip().lower()
    if key not in METRIC_TABLE:
        raise UserError(f"{source} {name!r} is not a metric clao ranks by", fix=(
            did_you_mean(key, METRIC_TABLE) + " " if did_you_mean(key, METRIC_TABLE) else "")
            + f"give one of {', '.join(METRIC_TABLE)}")
    return METRIC_TABLE[key]
