"""An example clao plugin: the `ao.crease` stage. Importing the package registers it; clao
imports it through this package's `clao.stages` entry point."""
from pathlib import Path

from .crease import Crease, CreaseParams, gaussian_weights  # noqa: F401  (registers)

GRAPH = Path(__file__).resolve().parent / "graphs" / "crease.yaml"
