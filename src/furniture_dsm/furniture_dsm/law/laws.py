"""The registry of control laws: a name maps to the stages it runs (Sec II-VI).

Every caller (the agent node, the simulator, the evaluation, the CLI) names a law the same way;
:func:`resolve_law` checks a name and resolves the alias ``recommended``. The compiled law
(:mod:`furniture_dsm.law.controller`) reads only the stage flags of :class:`Law`, never a name.

Stages, in the order they run:

1. initial dynamics: ``points`` (the HDSM baseline of Sec II-C: each control point follows its
   own attractor, Eq 1) or ``centre`` (soft decoupling, Eq 9-10: the centre's attractor and a turn
   rate, then the control points' rigid-body velocities);
2. ``drag``: the turn rate aims at the drag heading (Eq 11-12) instead of the goal heading;
3. modulation at each control point (Eq 2-5, 7) and the rigid-body fit (Eq 6);
4. ``safety``: the safety module's push (Eq 13-16);
5. ``stop``: ``none``, ``emergency`` (Sec VI, as printed, plus the neighbour-side one-sided stop,
   docs/interpretation.md #22) or ``one_sided`` (yield-hdsm: only the approaching motion is removed);
6. ``urgency``: a stalled agent raises the priority it publishes (furniture_dsm.law.urgency).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from ..errors import ConfigError

__all__ = ["Law", "LAWS", "LAW_DESCRIPTIONS", "RECOMMENDED_LAW", "OLD_LAW_KEY", "resolve_law", "law_of", "law_key",
           "INITIAL_POINTS", "INITIAL_CENTRE", "STOP_NONE", "STOP_EMERGENCY", "STOP_ONE_SIDED"]

INITIAL_POINTS, INITIAL_CENTRE = 0, 1
STOP_NONE, STOP_EMERGENCY, STOP_ONE_SIDED = 0, 1, 2


@dataclass(frozen=True)
class Law:
    """A control law: its name, one line of description, and its stages (see the module docstring)."""

    name: str
    description: str
    initial: int = INITIAL_CENTRE
    drag: bool = True
    safety: bool = False
    stop: int = STOP_NONE
    urgency: bool = False
    #: The centre's modulation (Eq 9 -> Eq 2) in the neighbours' moving frame too. False (ours): the
    #: centre's velocity is modulated around the neighbours as they stand (geometry only) and the moving
    #: frame of Eq 2 is applied once, at the control points (Eq 3), so a neighbour's velocity counts once
    #: (docs/interpretation.md #25). True: the first build's reading, in which it counted twice (passive
    #: agents then yield more under drag-hdsm than under hdsm); kept to reproduce that comparison.
    centre_moving_frame: bool = False

    @property
    def flags(self) -> tuple[int, int, int, int, int]:
        """``(initial, drag, safety, stop, centre_moving_frame)`` as ints: what the compiled law reads."""
        return int(self.initial), int(self.drag), int(self.safety), int(self.stop), int(self.centre_moving_frame)


#: The laws, by name (the same names in config, CLI, plots and docs).
LAWS: dict[str, Law] = {law.name: law for law in (
    Law("hdsm", "baseline HDSM (Sec II-C): each control point follows its own attractor, modulated, fused by Eq 6",
        initial=INITIAL_POINTS, drag=False),
    Law("soft-hdsm", "ablation: drag-hdsm without the drag heading (soft decoupling, Eq 9-10, turning to the goal)",
        drag=False),
    Law("drag-hdsm", "soft decoupling (Eq 9-10) and virtual-drag minimisation (Eq 11-12)"),
    Law("safe-hdsm", "drag-hdsm plus the safety module (Eq 13-16) and the emergency stop", safety=True,
        stop=STOP_EMERGENCY),
    Law("yield-hdsm", "recommended: safe-hdsm whose blocked agents gain priority and whose stop only blocks approach",
        safety=True, stop=STOP_ONE_SIDED, urgency=True),
)}
#: name -> description (the CLI's --list-laws).
LAW_DESCRIPTIONS: dict[str, str] = {name: law.description for name, law in LAWS.items()}
#: The law ``recommended`` resolves to.
RECOMMENDED_LAW = "yield-hdsm"


#: The key, option and parameter spelling of old (``algorithm``), still accepted wherever users type it.
OLD_LAW_KEY = "algorithm"


def law_key(data: dict, source: str, prefix: str = "") -> dict:
    """``data`` with the old key ``algorithm`` renamed ``law`` (YAML files with the old spelling keep working);
    both given: :class:`ConfigError` ``source: PREFIXalgorithm: ...``."""
    if OLD_LAW_KEY not in data:
        return data
    if "law" in data:
        raise ConfigError(source, prefix + OLD_LAW_KEY, "give either 'law' or its old spelling 'algorithm', not both")
    return {("law" if k == OLD_LAW_KEY else k): v for k, v in data.items()}


def resolve_law(name: Any, source: str = "", field: str = "law") -> str:
    """``name`` if it is a law (``recommended`` resolves), else :class:`ConfigError` ``source: field: ...``."""
    if name == "recommended":
        return RECOMMENDED_LAW
    if not isinstance(name, str) or name not in LAWS:
        raise ConfigError(source, field, f"unknown law {name!r} (expected one of {', '.join(LAWS)})")
    return name


def law_of(name) -> Law:
    """The :class:`Law` of ``name`` (``recommended`` resolves; a :class:`Law` is returned as is);
    unknown: :class:`ConfigError`."""
    if isinstance(name, Law):
        return name
    return LAWS[resolve_law(name)]
