"""One declarative specification behind every parameter surface (pure, no ROS).

A :class:`Spec` names a parameter, its type, default, unit, bounds and meaning. The same specs
build the control-law dataclasses (``config/params.yaml``), validate scenario files, declare the
ROS parameters of the nodes (descriptions and ranges) and write the README's parameter table
(``scripts/param_table.py``). :func:`check` is the one validator of a value against its spec:
every surface reports a bad value the same way, as one :class:`~furniture_dsm.errors.ConfigError`
line ``SOURCE: FIELD: PROBLEM``.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping, Optional, Sequence

from .errors import ConfigError

__all__ = ["Spec", "check", "check_number", "check_mapping", "KINDS"]

#: The value kinds a spec may hold.
KINDS = ("float", "int", "bool", "str", "floats", "vector")


@dataclass(frozen=True)
class Spec:
    """One parameter.

    Attributes
    ----------
    name : the field name (a key in YAML, a ROS parameter name).
    kind : ``float`` | ``int`` | ``bool`` | ``str`` | ``floats`` (a list of finite numbers of any
        length, e.g. a flat list of control points) | ``vector`` (exactly ``length`` numbers).
    default : the value when absent (``None``: required, or "unset" where ``optional``).
    unit : e.g. ``m``, ``1/s``, ``-``.
    doc : one line: meaning and trade-off.
    gt, ge, lt, le : bounds on numbers (on every element of ``floats``/``vector``).
    choices : allowed strings (``str``).
    length : element count of a ``vector``.
    optional : ``None`` is an allowed value (unset).
    read_only : a ROS parameter that cannot change at run time.
    """

    name: str
    kind: str
    default: Any
    unit: str = "-"
    doc: str = ""
    gt: Optional[float] = None
    ge: Optional[float] = None
    lt: Optional[float] = None
    le: Optional[float] = None
    choices: Optional[tuple] = None
    length: Optional[int] = None
    optional: bool = False
    read_only: bool = False
    extra: Mapping = field(default_factory=dict, compare=False)

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"{self.name}: unknown kind {self.kind!r}")

    @property
    def bounds_text(self) -> str:
        """The bounds as text, e.g. ``> 0``, ``[0, 1)``, ``>= 1``; empty when unbounded."""
        lo = (">", self.gt) if self.gt is not None else (">=", self.ge) if self.ge is not None else None
        hi = ("<", self.lt) if self.lt is not None else ("<=", self.le) if self.le is not None else None
        if lo and hi:
            return f"{'(' if lo[0] == '>' else '['}{lo[1]:g}, {hi[1]:g}{')' if hi[0] == '<' else ']'}"
        if lo:
            return f"{lo[0]} {lo[1]:g}"
        if hi:
            return f"{hi[0]} {hi[1]:g}"
        if self.choices:
            return " | ".join(map(str, self.choices))
        return ""

    def describe(self) -> str:
        """``[unit] doc, bounds``: the text of a ROS parameter description or a YAML comment."""
        unit = f"[{self.unit}] " if self.unit not in ("", "-") else ""
        bounds = self.bounds_text
        return f"{unit}{self.doc}" + (f"; {bounds}" if bounds and bounds not in self.doc else "")

    def check(self, value: Any, source: str, path: Optional[str] = None) -> Any:
        """``value`` validated and converted (see :func:`check`)."""
        return check(self, value, source, self.name if path is None else path)


def check_number(value: Any, source: str, path: str, *, gt=None, ge=None, lt=None, le=None,
                 integer: bool = False):
    """A finite number within the bounds (an ``int`` if ``integer``), else :class:`ConfigError`.

    Any real scalar is a number, numpy's included (a scene built in code passes ``np.float64``);
    booleans, strings and arrays are not.
    """
    if isinstance(value, bool) or type(value).__name__ == "bool_" or not isinstance(value, numbers.Real):
        raise ConfigError(source, path, f"must be a number, got {_short(value)}")
    v = float(value)
    if not math.isfinite(v):
        raise ConfigError(source, path, f"must be finite, got {_short(value)}")
    if integer and not v.is_integer():
        raise ConfigError(source, path, f"must be an integer, got {_short(value)}")
    for bound, ok, text in ((gt, lambda b: v > b, ">"), (ge, lambda b: v >= b, ">="), (lt, lambda b: v < b, "<"),
                            (le, lambda b: v <= b, "<=")):
        if bound is not None and not ok(float(bound)):
            raise ConfigError(source, path, f"must be {text} {float(bound):g}, got {_short(value)}")
    return int(v) if integer else v


def check(spec: Spec, value: Any, source: str, path: str) -> Any:
    """Validate ``value`` against ``spec``; return it converted (float, int, bool, str, tuple).

    Raises
    ------
    ConfigError
        ``source: path: problem``: a wrong type, NaN or infinite, out of bounds, not a choice.
    """
    if value is None:
        if spec.optional:
            return None
        raise ConfigError(source, path, "missing")
    bounds = dict(gt=spec.gt, ge=spec.ge, lt=spec.lt, le=spec.le)
    if spec.kind == "float":
        return check_number(value, source, path, **bounds)
    if spec.kind == "int":
        return check_number(value, source, path, integer=True, **bounds)
    if spec.kind == "bool":
        if not isinstance(value, bool):
            raise ConfigError(source, path, f"must be true or false, got {_short(value)}")
        return value
    if spec.kind == "str":
        if not isinstance(value, str):
            raise ConfigError(source, path, f"must be a string, got {_short(value)}")
        if spec.choices is not None and value not in spec.choices:
            raise ConfigError(source, path, f"must be one of {', '.join(map(str, spec.choices))}, got {value!r}")
        return value
    # floats / vector
    if isinstance(value, (str, bytes, Mapping)) or not hasattr(value, "__len__"):
        what = f"a list of {spec.length} numbers" if spec.kind == "vector" else "a list of numbers"
        raise ConfigError(source, path, f"must be {what}, got {_short(value)}")
    items = list(value)
    if spec.kind == "vector" and len(items) != spec.length:
        raise ConfigError(source, path, f"must be a list of {spec.length} numbers, got {_short(value)}")
    return tuple(check_number(x, source, f"{path}[{i}]", **bounds) for i, x in enumerate(items))


def check_mapping(specs: Sequence[Spec], data: Any, source: str, prefix: str = "", *,
                  required: Iterable[str] = ()) -> dict:
    """Validate a mapping field by field: ``{name: value}`` with defaults for absent fields.

    Unknown keys, missing ``required`` keys and invalid values raise :class:`ConfigError` with the
    dotted path (``prefix.name``).
    """
    def where(name: str) -> str:
        return f"{prefix}.{name}" if prefix else name

    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ConfigError(source, prefix or "(top level)", f"must be a mapping, got {type(data).__name__}")
    by_name = {s.name: s for s in specs}
    unknown = sorted(set(map(str, data)) - set(by_name))
    if unknown:
        raise ConfigError(source, where(unknown[0]), f"unknown field (expected one of {', '.join(by_name)})")
    for name in required:
        if name not in data:
            raise ConfigError(source, where(name), "missing")
    return {name: check(s, data.get(name, s.default), source, where(name)) for name, s in by_name.items()}


#: Longest text of a bad value quoted in an error (a 600 KB message must not make a 600 KB log line).
MAX_QUOTED = 60


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= MAX_QUOTED else text[:MAX_QUOTED - 3] + "..."
