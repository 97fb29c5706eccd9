"""The agent node's parameters, validated into a frozen :class:`AgentConfig`.

- :data:`AGENT_PARAMETERS`: one :class:`~furniture_dsm.spec.Spec` per node parameter (meaning, unit
  and range), in declaration order; the node declares them with these descriptions.
- :func:`agent_config`: parameter values (missing ones take their defaults) validated into an
  :class:`AgentConfig`; a bad value raises :class:`~furniture_dsm.errors.ConfigError`
  ``parameter: FIELD: PROBLEM``.
- :func:`scenario_defaults`: the parameters an agent takes from a scenario file or name.
- :data:`NAME_PATTERN_TEXT` (an agent's name) and :data:`DESCRIPTION_MIN_PERIOD_S` (yield-hdsm's
  rate limit on republished descriptions); ``NS_PER_S``, the agent modules' one unit constant.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass
from typing import Any, Mapping, Optional

from ..errors import ConfigError
from ..law import LAW_DESCRIPTIONS, SHAPES, Params, Shape, check_law, law_of, load_params, shape_from_dict
from ..law.laws import OLD_LAW_KEY
from ..law.bodies import PRIORITY_SPEC
from ..law.inputs import check_body, check_state
from ..law.shapes import shape_class
from ..law.shapes.base import MARGIN_SPEC
from ..scenario import agent_node_parameters, load_scenario, resolve_scenario
from ..spec import Spec, check
from .operator import parse_operators

__all__ = [
    "AGENT_PARAMETERS",
    "AgentConfig",
    "agent_config",
    "scenario_defaults",
    "DESCRIPTION_MIN_PERIOD_S",
    "NAME_PATTERN_TEXT",
]


SOURCE = "parameter"
NAME_PATTERN_TEXT = "[A-Za-z][A-Za-z0-9_]*"
#: yield-hdsm: the description is republished at most this often (s of simulated time) when the
#: effective priority changes (it changes every step while it ramps).
DESCRIPTION_MIN_PERIOD_S = 0.2
NS_PER_S = 1_000_000_000


def _shape_dimensions() -> tuple[Spec, ...]:
    """The size parameters of every registered footprint kind (a name shared by kinds appears once)."""
    out: dict[str, Spec] = {}
    for kind in SHAPES:
        for spec in shape_class(kind).DIMENSIONS:
            if spec.name not in out:
                out[spec.name] = dataclasses.replace(spec, doc=f"{kind} {spec.doc} (used by: {kind})")
            else:
                out[spec.name] = dataclasses.replace(out[spec.name], doc=out[spec.name].doc[:-1] + f", {kind})")
    return tuple(out.values())


#: The agent node's parameters, in declaration order: one :class:`~furniture_dsm.spec.Spec` each
#: (declared with these descriptions and ranges by the node, validated by :func:`agent_config`).
AGENT_PARAMETERS: tuple[Spec, ...] = (
    Spec("name", "str", "", "-", f"agent name, {NAME_PATTERN_TEXT}; its topics are /<name>/...; "
         "empty: the last component of the node namespace", read_only=True),
    Spec("scenario", "str", "", "-", "a scenario file or name (ward, three_beds): the agent of this name takes its "
         "body (shape, size, margin, control points), priority, goal, law and rate from it, as run_scenario.sh "
         "gives them; parameters given too override them (and the simulator refuses to start on a body unlike its "
         "own). Empty: the parameters alone", read_only=True),
    Spec("shape", "str", "rectangle", "-", f"footprint shape: {' | '.join(SHAPES)}", choices=SHAPES),
    *_shape_dimensions(),
    MARGIN_SPEC,
    Spec("control_points", "floats", None, "m", "body-frame control points as a flat list [x0, y0, x1, y1, ...]; "
         "unset: the shape's default (a rectangle two at +-0.2 length on its long axis, a circle one at its centre)",
         optional=True),
    PRIORITY_SPEC,
    Spec("law", "str", "", "-", f"control law: {' | '.join(LAW_DESCRIPTIONS)}; empty: the params file's"),
    Spec(OLD_LAW_KEY, "str", "", "-", "law's old spelling (launch files written with it); set one of the two"),
    Spec("goal", "floats", None, "m, m, rad", "goal pose [x, y, yaw] in map; unset: hold the first pose received; "
         "also set at run time on /<name>/goal", optional=True),
    Spec("rate", "float", 20.0, "Hz", "control rate: realtime, the agent answers at most about twice per period "
         "(faster odometry is decimated) and its watchdog runs at this rate", gt=0.0, le=1000.0),
    Spec("params_file", "str", "", "-", "control-law parameter YAML; empty: the shipped config/params.yaml"),
    Spec("lockstep", "bool", False, "-", "answer every odometry stamp exactly once, after every neighbour's "
         "odometry of that stamp arrived (deterministic runs with sim_node mode:=lockstep)", read_only=True),
    Spec("odom_timeout_s", "float", 0.5, "s", "realtime: without own odometry for this long the agent commands zero",
         gt=0.0),
    Spec("discovery_period_s", "float", 0.5, "s", "how often the ROS graph is scanned for agents that appear or "
         "leave", gt=0.0),
    Spec("stale_after_s", "float", 0.2, "s", "a neighbour whose latest odometry is older than this (in stamp time, "
         "against the agent's own) is stale: avoided at its last pose, at rest, its margin grown by the distance it "
         "could have travelled since", gt=0.0),
    Spec("stale_margin_max_m", "float", 1.0, "m", "bound on that growth of a stale neighbour's margin", ge=0.0),
    Spec("latency_compensation", "bool", True, "-", "realtime: decide for the moment the command takes effect: every "
         "body (own and neighbours) is moved forward with its last twist by the own state's age (now minus its "
         "publication) past its stamp (the own one with the commands it sent meanwhile), and neighbours' margins grow "
         "with that horizon (docs/latency.md; the paper assumes no delay). Lockstep has no delay and never predicts"),
    Spec("latency_threshold_s", "float", 0.05, "s", "latency compensation starts when the own state is older than "
         "this (a loaded machine; half a period at 10 Hz, where one period late uncompensated cost 0.15 m of "
         "clearance at 200 beds, docs/scale.md); below it the agent decides as the paper does", ge=0.0),
    Spec("max_latency_s", "float", 0.25, "s", "realtime: an own state older than this when answered is too old to act "
         "on (the commands of an overloaded machine would reach beds that have moved on): the agent commands zero "
         "and says so", gt=0.0),
    Spec("latency_margin_speed_m_s", "float", 0.5, "m/s", "neighbours' margins grow by this times the prediction "
         "horizon (the error of a constant-twist prediction)", ge=0.0),
    Spec("source_timeout_s", "float", 3.0, "s", "an odometry (own or a neighbour's) is taken from one publisher; "
         "another one replaces it only once it has been silent this long or left the ROS graph (a restarted "
         "simulator), until then its messages are ignored as foreign (longer than the simulator's 2 s lockstep "
         "republish period)", gt=0.0),
    Spec("state_source", "str", "furniture_sim", "-", "the node whose odometry the agent acts on, its own and its "
         "neighbours': the simulator, or on real robots the relay of their localisation; odometry from any other "
         "node is ignored, counted and reported. A relative name is the node of that name in the agent's ward (the "
         "default: /furniture_sim, or /ward2/furniture_sim in a ward pushed into /ward2), an absolute one (/relay) "
         "that node"),
    Spec("odom_source", "str", "", "-", "the node whose /<name>/odom is the agent's own state (relative: in the "
         "agent's ward, as state_source); empty: state_source. On robots with their own localisation: the "
         "localisation node, with state_source the ward_relay gathering every robot's odometry into the ward state"),
    Spec("operators", "str", "", "-", "shared control: who may steer this agent on /<name>/operator/cmd_vel "
         "(geometry_msgs/Twist, body frame): empty: nobody (the topic is not subscribed); '*': any node; else fully "
         "qualified node names, comma-separated (e.g. /teleop_twist_keyboard). While an operator's twist is younger "
         "than operator_timeout_s the agent aims at the virtual goal that twist leads to instead of its goal: the "
         "law still avoids every neighbour and keeps the margins (furniture_dsm.agent.operator)", read_only=True),
    Spec("operator_timeout_s", "float", 0.5, "s", "an operator silent this long gives the agent back to its goal",
         gt=0.0),
)
_SPECS = {p.name: p for p in AGENT_PARAMETERS}


@dataclass(frozen=True)
class AgentConfig:
    """Validated agent parameters (see :data:`AGENT_PARAMETERS`). No field has a default of its own: every
    value comes from :func:`agent_config`, whose defaults are the specs' (one declaration each)."""

    name: str
    footprint: Shape
    priority: float
    goal: Optional[tuple]
    law: str
    params: Params
    rate_hz: float
    lockstep: bool
    odom_timeout_s: float
    discovery_period_s: float
    params_file: str
    stale_after_s: float
    stale_margin_max_m: float
    source_timeout_s: float
    latency_compensation: bool
    latency_threshold_s: float
    max_latency_s: float
    latency_margin_speed_m_s: float
    state_source: str
    odom_source: str
    operators: tuple
    operator_timeout_s: float

    @property
    def urgency(self) -> bool:
        """The agent raises its published priority when it makes no progress (yield-hdsm)."""
        return law_of(self.law).urgency

    @property
    def own_odom_source(self) -> str:
        """The node whose ``/<name>/odom`` the agent acts on: ``odom_source``, else ``state_source``."""
        return self.odom_source or self.state_source

    @property
    def period_s(self) -> float:
        """1 / rate (s)."""
        return 1.0 / self.rate_hz


def _value(values: Mapping, key: str) -> Any:
    return check(_SPECS[key], values.get(key, _SPECS[key].default), SOURCE, key)


def agent_config(values: Mapping[str, Any], params: Optional[Params] = None, ward_namespace: str = "/") -> AgentConfig:
    """Validate parameter values (missing ones take their defaults) into an :class:`AgentConfig`.

    ``params``: already loaded control-law parameters; None loads ``params_file``. ``ward_namespace``:
    the agent's ward's (``/``, or e.g. ``/ward2``), where the relative node names of ``state_source`` and
    ``odom_source`` are (the config holds them fully qualified).

    Raises
    ------
    ConfigError
        ``parameter: FIELD: PROBLEM`` for the first invalid value (unknown names are rejected too).
    """
    unknown = sorted(set(values) - set(_SPECS))
    if unknown:
        raise ConfigError(SOURCE, unknown[0], f"unknown parameter (expected one of {', '.join(_SPECS)})")
    name = _value(values, "name")
    if not re.fullmatch(NAME_PATTERN_TEXT, name):
        raise ConfigError(SOURCE, "name", f"must match {NAME_PATTERN_TEXT} (a ROS name), got {name!r}")
    kind = _value(values, "shape")
    dims = {spec.name: _value(values, spec.name) for spec in shape_class(kind, SOURCE, "shape").DIMENSIONS}
    flat = _value(values, "control_points")
    cps: Optional[list] = None
    if flat:
        if len(flat) % 2:
            raise ConfigError(SOURCE, "control_points",
                              f"must hold pairs [x0, y0, x1, y1, ...], got {len(flat)} numbers")
        cps = [[flat[i], flat[i + 1]] for i in range(0, len(flat), 2)]
    footprint = shape_from_dict({"shape": kind, **dims, "margin": _value(values, "margin"), "control_points": cps},
                                SOURCE)
    priority = _value(values, "priority")
    goal_list = _value(values, "goal")
    goal = None
    if goal_list:
        if len(goal_list) != 3:
            raise ConfigError(SOURCE, "goal", f"must be [x, y, yaw], got {list(goal_list)!r}")
        goal = tuple(goal_list)
    rate = _value(values, "rate")
    params_file = _value(values, "params_file")
    lockstep = _value(values, "lockstep")
    odom_timeout = _value(values, "odom_timeout_s")
    discovery = _value(values, "discovery_period_s")
    stale_after = _value(values, "stale_after_s")
    stale_margin = _value(values, "stale_margin_max_m")
    source_timeout = _value(values, "source_timeout_s")
    if params is None:
        try:
            params = load_params(params_file or None)
        except ConfigError as exc:
            raise ConfigError(SOURCE, "params_file", str(exc)) from None
    law_name = _value(values, "law")
    old_name = _value(values, OLD_LAW_KEY)
    if law_name and old_name and law_name != old_name:
        raise ConfigError(SOURCE, OLD_LAW_KEY, f"{old_name!r} contradicts law {law_name!r} (it is law's old spelling)")
    law_name = law_name or old_name or params.law
    check_law(law_name, SOURCE, "law" if _value(values, "law") or not old_name else OLD_LAW_KEY)
    check_body(footprint, priority, params.inputs, SOURCE)  # the law's input bounds: as a neighbour sees it
    if goal is not None:
        check_state(goal, (0.0, 0.0, 0.0), params.inputs, SOURCE, "goal.")
    return AgentConfig(name=name, footprint=footprint, priority=priority, goal=goal, law=law_name,
                       params=params, rate_hz=rate, lockstep=lockstep, odom_timeout_s=odom_timeout,
                       discovery_period_s=discovery, params_file=params_file, stale_after_s=stale_after,
                       stale_margin_max_m=stale_margin, source_timeout_s=source_timeout,
                       latency_compensation=_value(values, "latency_compensation"),
                       latency_threshold_s=_value(values, "latency_threshold_s"),
                       max_latency_s=_value(values, "max_latency_s"),
                       latency_margin_speed_m_s=_value(values, "latency_margin_speed_m_s"),
                       state_source=_state_source(_value(values, "state_source"), "state_source", ward_namespace),
                       odom_source=_state_source(_value(values, "odom_source"), "odom_source", ward_namespace)
                       if _value(values, "odom_source") else "",
                       operators=parse_operators(_value(values, "operators"), SOURCE, "operators"),
                       operator_timeout_s=_value(values, "operator_timeout_s"))


def scenario_defaults(value: str, name: str) -> dict:
    """The parameters agent ``name`` takes from scenario ``value`` (a file, or a name such as ``ward``):
    :func:`furniture_dsm.scenario.agent_node_parameters`. Raises :class:`ConfigError` (one line: the
    file and field of a bad scenario, or ``parameter: scenario: ...`` for an agent it does not have)."""
    path = resolve_scenario(value, SOURCE, "scenario")
    return agent_node_parameters(load_scenario(path), name, f"{SOURCE}: scenario: {path}")


def _state_source(node: str, field: str = "state_source", ward_namespace: str = "/") -> str:
    """``state_source``, ``odom_source``: a node name, fully qualified (``/furniture_sim``, ``/ward2/relay``)
    or relative to the ward's namespace (``furniture_sim``: ``<ward_namespace>/furniture_sim``, as ROS
    resolves a relative name); returned fully qualified."""
    if not re.fullmatch(r"/?[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*", node):
        raise ConfigError(SOURCE, field, f"must be a node name such as furniture_sim (in the agent's ward) or "
                          f"/furniture_sim (fully qualified), got {node!r}")
    return node if node.startswith("/") else f"{ward_namespace.rstrip('/')}/{node}"
