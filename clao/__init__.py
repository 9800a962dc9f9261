"""clao: ambient occlusion on OpenCL, as a graph of stages, measured against ray tracing."""
from __future__ import annotations

__version__ = "0.1.0"

from .api import Result, load_sweep, render, sweep  # noqa: E402
from .errors import ClaoError, EnvironmentProblem, UserError  # noqa: E402

__all__ = ["render", "sweep", "load_sweep", "Result", "ClaoError", "UserError", "EnvironmentProblem", "__version__"]
