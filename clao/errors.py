"""Named errors. The command line catches `ClaoError` once and prints one line.

`UserError` (exit 2) is a mistake in what the user gave: a file, a value, a name.
`EnvironmentProblem` (exit 3) is the machine: no OpenCL, a kernel that will not build, memory.
`BudgetNotMet` (exit 4) is `clao tune` finding nothing within its budget.
"""
from __future__ import annotations


class ClaoError(Exception):
    exit_code = 1

    def __init__(self, message: str, *, file: str | None = None, line: int | None = None,
                 fix: str | None = None):
        super().__init__(message)
        self.message = message
        self.file = file
        self.line = line
        self.fix = fix

    def __str__(self) -> str:
        where = ""
        if self.file:
            where = f"{self.file}:{self.line}: " if self.line else f"{self.file}: "
        text = where + self.message
        if self.fix:
            text += f" (fix: {self.fix})"
        return text


class UserError(ClaoError):
    exit_code = 2


class SceneError(UserError):
    pass


class GraphError(UserError):
    pass


class DeviceSelectionError(UserError):
    pass


class InputShapeError(UserError, ValueError):
    """Arrays given to a stage that do not have the shapes its ports declare."""


class MissingInputError(GraphError):
    """An input a stage needs, for its ports or for its parameters (`multibounce` needs
    `albedo`), that is not connected in the graph or not given to the stage."""


class UnknownStageError(UserError, KeyError):
    """A stage name that is not registered (a KeyError too, for code that looks names up)."""

    __str__ = ClaoError.__str__


class InternalError(ClaoError):
    """A bug in clao (or in a stage) found before it could do damage: exit 1."""
    exit_code = 1


class EnvironmentProblem(ClaoError):
    exit_code = 3


class NoOpenCLError(EnvironmentProblem):
    pass


class KernelBuildError(EnvironmentProblem):
    pass


class UnusableDeviceError(EnvironmentProblem):
    """A device that is present but whose compiler cannot build (its probe failed)."""


class PluginKernelError(UserError):
    """A kernel of another package's stage that does not compile: its author's mistake."""


class DeviceMemoryError(EnvironmentProblem):
    pass


class HostMemoryError(EnvironmentProblem):
    pass


class BudgetNotMet(ClaoError):
    """`clao tune`: no setting met the time budget when re-measured. Raised after the trial
    record is written; `summary` is what tune.json holds."""
    exit_code = 4

    def __init__(self, message: str, *, fix: str | None = None, summary: dict | None = None):
        super().__init__(message, fix=fix)
        self.summary = summary


# Where a user reads each file format: the pages of docs/ in clao's source (a "see FILE,
# Heading" names a section of that page). FILE_FORMATS is the index of all of them.
SCENE_FORMAT = "see docs/scene-format.md"
GRAPH_FORMAT = "see docs/graph-format.md"
SWEEP_FORMAT = "see docs/cli.md, Sweep files"
FILE_FORMATS = "see docs/README.md"
