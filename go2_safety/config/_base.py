"""Base class and helpers shared by every configuration section.

Sections are frozen pydantic models that forbid unknown keys. Each field documents its
unit in its description (``[m]``, ``[s]``, ``[rad]``, ``[m/s]``). Validation happens at
load and on every :meth:`Section.replace` (the one way to derive a changed config); errors
are re-raised as :class:`go2_safety.errors.ConfigError` naming the field path, e.g. ``controller.alpha: Input should be less than 1 (got 1.2)``.
"""

from __future__ import annotations

from typing import Annotated, Any, TypeVar

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, ValidationError

from go2_safety.config.safe_yaml import read_yaml
from go2_safety.errors import ConfigError

__all__ = ["NonNegFloat", "PositiveFloat", "Region", "Section", "Vec2", "format_validation_error", "read_yaml",
           "validate_mapping"]


S = TypeVar("S", bound="Section")


class Section(BaseModel):
    """A frozen, strictly-keyed configuration section."""

    model_config = ConfigDict(frozen=True, extra="forbid", validate_default=True, allow_inf_nan=False)

    def replace(self: S, **changes: Any) -> S:
        """A copy with ``changes`` applied, the whole section re-validated (the one way to change a config).

        Unlike ``model_copy(update=...)`` this checks every field and the section's own
        validators again, nested sections included (a nested value given as a section is
        dumped and validated afresh): ``cfg.replace(camera=cfg.camera.replace(uri="x"))``.
        A nested value given as a mapping replaces that whole sub-section. An unknown key or
        a bad value raises :class:`ConfigError` naming the field, e.g.
        ``ControllerConfig.replace: invalid configuration: alpha: ...``. The result is frozen.
        """
        data = self.model_dump(round_trip=True)
        for key, value in changes.items():
            data[key] = value.model_dump(round_trip=True) if isinstance(value, BaseModel) else value
        try:
            return type(self).model_validate(data)
        except ValidationError as err:
            raise format_validation_error(err, f"{type(self).__name__}.replace") from None


PositiveFloat = Annotated[float, Field(gt=0.0)]
NonNegFloat = Annotated[float, Field(ge=0.0)]
Vec2 = tuple[float, float]


def _check_region(region: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
    xmin, ymin, xmax, ymax = region
    if not (xmin < xmax and ymin < ymax):
        raise ValueError("must be (xmin, ymin, xmax, ymax) with xmin < xmax and ymin < ymax")
    return region


#: An axis-aligned rectangle (xmin, ymin, xmax, ymax) [m], non-empty.
Region = Annotated[tuple[float, float, float, float], AfterValidator(_check_region)]


def in_region(point: Vec2, region: Region) -> bool:
    """Whether ``point`` (x, y) [m] lies strictly inside ``region``."""
    xmin, ymin, xmax, ymax = region
    return xmin < point[0] < xmax and ymin < point[1] < ymax


def format_validation_error(err: ValidationError, source: str = "config") -> ConfigError:
    """Turn a pydantic error into a one-line ConfigError naming each bad field (``; ``-separated)."""
    lines = []
    for item in err.errors():
        path = ".".join(str(p) for p in item["loc"])
        msg = item["msg"]
        if item["type"] == "extra_forbidden":
            msg = "unknown key (check the spelling; see configs/sim.yaml for every key)"
        got = item.get("input")
        quiet = item["type"] in ("extra_forbidden", "missing") or isinstance(got, dict)  # a section check: no dump
        suffix = "" if quiet else f" (got {got!r})"
        if msg.startswith("Value error, "):  # a model validator's message: it names the fields itself
            msg = msg[len("Value error, "):]
        lines.append(f"{path}: {msg}{suffix}" if item["loc"] else f"{msg}{suffix}")
    return ConfigError(f"{source}: invalid configuration: " + "; ".join(lines))  # one line for the CLI




def validate_mapping(model: type[S], data: Any, source: str, what: str = "configuration") -> S:
    """Validate a mapping (as read from YAML; None = all defaults) into ``model``; errors name the field."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: a {what} must be a mapping of keys, got {type(data).__name__}")
    try:
        return model.model_validate(data)
    except ValidationError as err:
        raise format_validation_error(err, source) from None
