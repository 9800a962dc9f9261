"""Stage parameters: the pydantic base model, and the roles and tuning ranges a parameter
declares once so that sweep, `clao tune` and the hard-case scaling never name a technique."""
from __future__ import annotations

from typing import Any, ClassVar

from pydantic import BaseModel, ConfigDict, Field, PrivateAttr


class StageParams(BaseModel):
    """Base of every stage's parameter model: unknown keys are errors; floats may be inf."""
    model_config = ConfigDict(extra="forbid", validate_assignment=True)
    # schedule knobs given as parameters (`--set ssao.pixels_per_item=1`): not parameters of
    # the technique, kept beside them for `clao.core.schedule.choose_schedule`
    _schedule: dict = PrivateAttr(default_factory=dict)
    # tunable parameters that `clao tune` leaves out because others it searches override
    # them (a slice method's quality preset, once its count and steps are searched)
    TUNE_SUPERSEDED: ClassVar[tuple[str, ...]] = ()

    def forced_schedule(self) -> dict:
        return dict(self._schedule)

    def with_schedule(self, forced: dict) -> "StageParams":
        """A copy that also forces these schedule knobs."""
        out = self.model_copy()
        out._schedule = {**self._schedule, **forced}
        return out

    def effective_value(self, name: str):
        """The value parameter `name` takes effect with: itself, or where None stands for
        "what the preset says" (a slice count, a sample count), the preset's value, so that
        `clao tune` can start its search from the settings a graph really runs."""
        return getattr(self, name)


# Parameter roles: what a parameter *means*, declared once in the stage's model, so that the
# sweep, `clao tune` and the hard-case scaling never name a technique.
#   ao_radius: the world-space distance that defines what the AO estimates; the reference's
#              `max_distance` is set to it, and tuning never changes it (implies a length).
#   length:    a world-space length; scaled with the scene's size.
#   seed:      a random seed; never tuned.
ROLE_AO_RADIUS = "ao_radius"
ROLE_LENGTH = "length"
ROLE_SEED = "seed"
ROLES = (ROLE_AO_RADIUS, ROLE_LENGTH, ROLE_SEED)


def param(default: Any = ..., *, role: str | None = None, tune: Any = None,
          log: bool = False, **field_kwargs):
    """A pydantic `Field` that also declares the parameter's role and tuning range.

    `tune` is `(low, high)` for a number (`log=True` searches it on a log scale) or a list
    of choices; None means the parameter is not tuned. Read back by `param_roles` and
    `tuning_space`.
    """
    if role is not None and role not in ROLES:
        raise ValueError(f"unknown parameter role {role!r}; one of {ROLES}")
    extra: dict[str, Any] = {}
    if role is not None:
        extra["clao_role"] = role
    if tune is not None:
        if isinstance(tune, tuple):
            if len(tune) != 2 or not tune[0] < tune[1]:
                raise ValueError(f"tune range {tune!r} must be (low, high) with low < high")
            extra["clao_tune"] = {"low": tune[0], "high": tune[1], "log": bool(log)}
        else:
            choices = list(tune)
            if not choices:
                raise ValueError("tune choices must not be empty")
            extra["clao_tune"] = {"choices": choices}
    return Field(default, json_schema_extra=extra or None, **field_kwargs)


def _extra(field_info) -> dict:
    extra = field_info.json_schema_extra
    return extra if isinstance(extra, dict) else {}


def param_roles(params_cls: type[BaseModel]) -> dict[str, str]:
    """{parameter: role} for the parameters of a stage's model that declare one."""
    return {name: _extra(f)["clao_role"] for name, f in params_cls.model_fields.items()
            if "clao_role" in _extra(f)}


def params_with_role(params_cls: type[BaseModel], role: str) -> list[str]:
    """Parameter names with `role`; asking for `length` includes the `ao_radius`."""
    roles = param_roles(params_cls)
    wanted = {role, ROLE_AO_RADIUS} if role == ROLE_LENGTH else {role}
    return [name for name, r in roles.items() if r in wanted]


def tuning_space(params_cls: type[BaseModel]) -> dict[str, dict]:
    """{parameter: {"low", "high", "log"} or {"choices"}} for the tunable parameters.

    The AO radius and seeds are never included, whatever they declare.
    """
    roles = param_roles(params_cls)
    return {name: dict(_extra(f)["clao_tune"]) for name, f in params_cls.model_fields.items()
            if "clao_tune" in _extra(f) and roles.get(name) not in (ROLE_AO_RADIUS, ROLE_SEED)}
