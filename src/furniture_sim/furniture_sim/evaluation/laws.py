"""The laws a campaign compares: the control laws of :mod:`furniture_dsm.law` and ORCA.

Evaluation protocol (Sec VII-A/D, spec-notes):

- DSM runs (and ``orca-margin``) stop at the first virtual collision ("agents are stopped
  before a collision happens"); such a run counts as a failure. Overlap of the true
  footprints is then measured on what was simulated, i.e. up to that step.
- ``orca`` plans for enclosing circles and knows no margin; it is not stopped, its virtual
  collisions are reported, and a run counts as a failure when true footprints overlap.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Callable, Optional

from furniture_dsm.errors import ConfigError
from furniture_dsm.law import LAW_DESCRIPTIONS as DSM_LAWS
from furniture_dsm.law import RECOMMENDED_LAW

from ..generator import scenario_rng
from furniture_dsm.scenario import Scenario
from ..simulator import SimResult, simulate
from .orca import ORCA_DESCRIPTION, ORCA_MARGIN_DESCRIPTION, PERTURBATION_STREAM, simulate_orca

if TYPE_CHECKING:
    from .jobs import CampaignSettings, Job

__all__ = ["Contender", "REGISTRY", "ALIASES", "DEFAULT_LAWS", "resolve_laws"]


@dataclass(frozen=True)
class Contender:
    """One entry of the registry: a law as a campaign runs it (a DSM law of :mod:`furniture_dsm.law`, or ORCA).

    Attributes
    ----------
    name : the name used in the CLI, results.csv, plots and docs.
    description : one line, printed by ``furniture-eval --list-laws``.
    run : ``run(scenario, settings, job) -> SimResult``.
    failure : the results.csv column whose truth disqualifies a run (it then counts as not
        converged and is left out of D-bar): ``virtual_collision`` (the paper's protocol) or
        ``overlap`` (true footprints intersect; for planners that know no margin).
    unsupported : ``unsupported(scenario) -> reason or None``: scenes the law cannot run
        (they are left out of its jobs, and the campaign says so).
    """

    name: str
    description: str
    run: Callable[[Scenario, "CampaignSettings", "Job"], SimResult]
    failure: str = "virtual_collision"
    unsupported: Callable[[Scenario], Optional[str]] = lambda scenario: None


def _run_dsm(scenario: Scenario, settings: "CampaignSettings", job: "Job") -> SimResult:
    return simulate(scenario, settings.params, job.law, max_steps=settings.max_steps,
                    stop_on_collision=settings.stop_on_collision, stop_when_still=True)


def _orca_runner(pad_to_margin: bool, stop_on_collision: bool):
    def run(scenario: Scenario, settings: "CampaignSettings", job: "Job") -> SimResult:
        orca = replace(settings.orca, pad_to_margin=True) if pad_to_margin else settings.orca
        rng = scenario_rng(job.seed, job.n_agents, job.scenario, PERTURBATION_STREAM)
        return simulate_orca(scenario, settings.params, orca, rng=rng, max_steps=settings.max_steps,
                             stop_on_collision=stop_on_collision and settings.stop_on_collision)
    return run


def _orca_unsupported(scenario: Scenario) -> Optional[str]:
    if scenario.walls:  # RVO2 takes polygon obstacles, but our ORCA is given none: it would drive through walls
        return "walls: this ORCA baseline is given the agents only, no obstacles, and would drive through them"
    passive = [a.name for a in scenario.agents if not a.controlled]
    return f"agents not controlled ({', '.join(passive)}): ORCA assumes every agent reciprocates" if passive else None


#: Every law the campaign knows, in the order of tables and plots. Adding one is one line;
#: a new DSM law added to ``furniture_dsm.law.LAW_DESCRIPTIONS`` appears here by itself.
REGISTRY: dict[str, Contender] = {
    **{name: Contender(name, desc, _run_dsm) for name, desc in DSM_LAWS.items()},
    "orca": Contender("orca", ORCA_DESCRIPTION, _orca_runner(False, False), failure="overlap",
                      unsupported=_orca_unsupported),
    "orca-margin": Contender("orca-margin", ORCA_MARGIN_DESCRIPTION, _orca_runner(True, True),
                             unsupported=_orca_unsupported),
}

#: Names that stand for several laws in ``--laws`` (one line each).
ALIASES: dict[str, tuple[str, ...]] = {
    "all": tuple(REGISTRY),
    "dsm": tuple(DSM_LAWS),
    "paper": ("hdsm", "drag-hdsm", "safe-hdsm"),
    "recommended": (RECOMMENDED_LAW,),
    "ablation": ("hdsm", "soft-hdsm", "drag-hdsm"),
}

#: The laws of a campaign without ``--laws``: the paper's three, the recommended law and
#: the ORCA baselines (6 x 8 sizes x 100 scenes = 4,800 runs); ``all`` adds the ablation soft-hdsm.
DEFAULT_LAWS = "hdsm,drag-hdsm,safe-hdsm,yield-hdsm,orca,orca-margin"


def resolve_laws(spec: str) -> tuple[str, ...]:
    """``"hdsm,orca"`` or aliases (``all``, ``dsm``, ...) to law names, registry order kept per item.

    Raises :class:`ConfigError` (``--laws: ...``) on an unknown or empty name.
    """
    names: list[str] = []
    for item in (s.strip() for s in str(spec).split(",")):
        if not item:
            raise ConfigError("--laws", "", f"empty name in {spec!r}")
        if item in ALIASES:
            expanded = ALIASES[item]
        elif item in REGISTRY:
            expanded = (item,)
        else:
            known = ", ".join([*REGISTRY, *ALIASES])
            raise ConfigError("--laws", "", f"unknown law {item!r} (expected one of {known})")
        names.extend(n for n in expanded if n not in names)
    return tuple(names)
