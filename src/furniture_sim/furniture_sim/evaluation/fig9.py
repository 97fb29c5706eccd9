"""Fig 9 from a campaign's results.csv: the three panels per scene family, and summary.md.

Each scene family (results.csv's ``scenes``) gets its own column of panels and its own tables; the
paper's curves are drawn beside the ``paper`` family only, the one sampled as the authors' scenes
are (on other families a comparison with them would mix the scenes' difficulty into the law's).

Rates per (law, N), in percent of the scenarios run (Sec VII-A, spec-notes):

- convergence: the run converged (every bed at its goal pose) and was not disqualified, i.e.
  had no virtual collision (laws judged by the paper's metric) or no footprint overlap
  (``orca``, which knows no margin); see :attr:`furniture_sim.evaluation.laws.Contender.failure`;
- virtual collisions: a control point entered another bed's margin at some step;
- overlaps: true footprints intersected at some step (from the geometry alone);
- D-bar (Eq 17): over the runs that were not disqualified, converged or not, as the paper's
  caption says ("only no-collision scenarios were considered").

The paper's numbers are those stored with the authors' results (``PAPER``; collisions were
plotted for N = 3..9 only, D-bar medians are known at N = 3 and 10 only).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from .laws import REGISTRY

__all__ = ["PAPER", "PAPER_DBAR_MEDIAN", "PAPER_SCENES", "Cell", "aggregate", "by_family", "plot_fig9",
           "summary_markdown", "DIFF_POINTS"]

#: Published Fig 9 curves (percent of 100 scenarios), N -> value (paper-fig9.csv).
PAPER: dict[str, dict[str, dict[int, float]]] = {
    "convergence": {
        "safe-hdsm": dict(zip(range(3, 11), (97, 93, 86, 79, 73, 66, 58, 47))),
        "drag-hdsm": dict(zip(range(3, 11), (96, 76, 52, 37, 19, 7, 1, 0))),
        "hdsm": dict(zip(range(3, 11), (67, 36, 17, 7, 3, 0, 0, 0))),
    },
    "collisions": {
        "safe-hdsm": dict(zip(range(3, 10), (0, 0, 0, 0, 0, 1, 1))),
        "drag-hdsm": dict(zip(range(3, 10), (1, 11, 26, 45, 70, 79, 87))),
        "hdsm": dict(zip(range(3, 10), (17, 38, 56, 74, 87, 97, 99))),
    },
}
#: Published D-bar medians: law -> N -> median.
PAPER_DBAR_MEDIAN: dict[str, dict[int, float]] = {"drag-hdsm": {3: 1.102, 10: 2.248}, "hdsm": {3: 1.105, 10: 2.503}}
#: The scene family the paper's numbers are drawn beside.
PAPER_SCENES = "paper"
#: A difference to the paper larger than this (percentage points) is flagged in summary.md.
DIFF_POINTS = 10.0

#: Fixed colours, so a law looks the same in every figure; others take the next free one.
_COLOURS = {"hdsm": "tab:blue", "soft-hdsm": "tab:olive", "drag-hdsm": "tab:orange", "safe-hdsm": "tab:green",
            "orca": "tab:purple", "orca-margin": "tab:brown"}
_SPARE_COLOURS = ("tab:red", "tab:pink", "tab:cyan", "tab:gray")
#: Fixed markers too: curves that coincide (four at 100 %, three at 0 %) stay told apart.
_MARKERS = {"hdsm": "o", "soft-hdsm": "v", "drag-hdsm": "s", "safe-hdsm": "D", "yield-hdsm": "^", "orca": "P",
            "orca-margin": "X"}
_SPARE_MARKERS = ("<", ">", "h", "*")
#: The rate curves are shifted sideways by this fraction of their box offset (the boxes' own spread),
#: so that equal values at one N sit side by side instead of on top of each other.
_CURVE_OFFSET = 0.6
#: The D-bar axis spans this percentile range of the boxes (outliers beyond are cut off)...
_DBAR_YLIM_PERCENTILE = 95
_DBAR_YLOW_PERCENTILE = 1
#: ...with this much room (fraction of the span) above and below.
_DBAR_YPAD = 0.08


@dataclass(frozen=True)
class Cell:
    """Aggregates of one (law, N); rates in percent, ``dbar`` the D-bar values (sorted)."""

    runs: int
    convergence: float
    position_convergence: float
    virtual_collisions: float
    overlaps: float
    dbar: np.ndarray

    @property
    def dbar_median(self) -> float:
        return float(np.median(self.dbar)) if self.dbar.size else float("nan")

    @property
    def dbar_iqr(self) -> tuple[float, float]:
        if not self.dbar.size:
            return (float("nan"), float("nan"))
        return float(np.percentile(self.dbar, 25)), float(np.percentile(self.dbar, 75))


def _failure(row) -> bool:
    alg = REGISTRY.get(row["law"])
    return bool(row[alg.failure if alg else "virtual_collision"])


def by_family(rows: Sequence[dict]) -> dict[str, list[dict]]:
    """The rows of each scene family (``scenes``), families in order: ``paper``, ``ours``, then by name."""
    out: dict[str, list[dict]] = {}
    for r in rows:
        out.setdefault(r["scenes"], []).append(r)
    first = {PAPER_SCENES: 0, "ours": 1}
    return {k: out[k] for k in sorted(out, key=lambda k: (first.get(k, 2), k))}


def aggregate(rows: Sequence[dict]) -> dict[tuple[str, int], Cell]:
    """(law, N) -> :class:`Cell` from typed rows of one family (:func:`.store.read_rows`)."""
    groups: dict[tuple[str, int], list[dict]] = {}
    for r in rows:
        groups.setdefault((r["law"], r["n_agents"]), []).append(r)
    out = {}
    for key, rs in groups.items():
        n = len(rs)
        ok = [not _failure(r) for r in rs]
        dbar = np.sort([r["relative_distance"] for r, good in zip(rs, ok)
                        if good and math.isfinite(r["relative_distance"])])
        out[key] = Cell(
            runs=n,
            convergence=100.0 * sum(r["converged"] and good for r, good in zip(rs, ok)) / n,
            position_convergence=100.0 * sum(r["converged_position"] and good for r, good in zip(rs, ok)) / n,
            virtual_collisions=100.0 * sum(r["virtual_collision"] for r in rs) / n,
            overlaps=100.0 * sum(r["overlap"] for r in rs) / n,
            dbar=np.asarray(dbar, float),
        )
    return out


def _ordered(names) -> list[str]:
    order = {name: i for i, name in enumerate(REGISTRY)}
    return sorted(set(names), key=lambda a: (order.get(a, len(order)), a))


def _colours(laws: Sequence[str]) -> dict[str, str]:
    spare = iter(_SPARE_COLOURS * (1 + len(laws)))
    return {a: _COLOURS.get(a) or next(spare) for a in laws}


def _markers(laws: Sequence[str]) -> dict[str, str]:
    spare = iter(_SPARE_MARKERS * (1 + len(laws)))
    return {a: _MARKERS.get(a) or next(spare) for a in laws}


def _dbar_range(cells, paper_dbar) -> tuple[float, float]:
    """The D-bar axis that fits its boxes and the paper's medians drawn beside them (NaN, NaN if none)."""
    boxes = [c.dbar for c in cells.values() if c.dbar.size]
    if not boxes:
        return float("nan"), float("nan")
    medians = [m for d in paper_dbar.values() for m in d.values()]
    high = max([*(np.percentile(d, _DBAR_YLIM_PERCENTILE) for d in boxes), *(float(d.max()) for d in boxes
                if d.size < 5), *medians])
    low = min([*(np.percentile(d, _DBAR_YLOW_PERCENTILE) for d in boxes), *medians])
    pad = _DBAR_YPAD * max(high - low, 1e-3)
    return low - pad, high + pad


def _panels(axes, rows: Sequence[dict], with_paper: bool) -> tuple[float, float]:
    """Fig 9's three panels (D-bar boxes, convergence, virtual collisions vs N) of one family on ``axes``;
    returns the range of the D-bar axis that shows its boxes (NaN, NaN if none)."""
    ax_d, ax_c, ax_x = axes
    cells = aggregate(rows)
    algs = _ordered(a for a, _ in cells)
    ns = sorted({n for _, n in cells})
    col, mark = _colours(algs), _markers(algs)
    width = 0.8 / max(len(algs), 1)
    paper_dbar = PAPER_DBAR_MEDIAN if with_paper else {}
    for k, a in enumerate(algs):
        offset = (k - (len(algs) - 1) / 2) * width
        data = [cells[(a, n)].dbar if (a, n) in cells else np.array([]) for n in ns]
        keep = [i for i, d in enumerate(data) if d.size]
        if keep:
            bp = ax_d.boxplot([data[i] for i in keep], positions=[ns[i] + offset for i in keep], widths=width * 0.9,
                              patch_artist=True, showfliers=True, manage_ticks=False,
                              flierprops=dict(marker=".", markersize=3, markeredgecolor=col[a]),
                              medianprops=dict(color="black"))
            for box in bp["boxes"]:
                box.set(facecolor=col[a], alpha=0.6, edgecolor=col[a])
        ax_d.plot([], [], "s", color=col[a], alpha=0.6, label=a)
        for n, med in paper_dbar.get(a, {}).items():
            if n in ns:
                ax_d.plot(n + offset, med, "*", color=col[a], markeredgecolor="black", markersize=11,
                          label=f"{a} (paper median)" if n == min(paper_dbar[a]) else None)
        xs = [n for n in ns if (a, n) in cells]
        shifted = [n + _CURVE_OFFSET * offset for n in xs]
        style = dict(color=col[a], marker=mark[a], markersize=5, linewidth=1.2, label=a)
        ax_c.plot(shifted, [cells[(a, n)].convergence for n in xs], "-", **style)
        ax_x.plot(shifted, [cells[(a, n)].virtual_collisions for n in xs], "-", **style)
        ov = [cells[(a, n)].overlaps for n in xs]
        if any(ov):
            ax_x.plot(shifted, ov, ":", marker=".", color=col[a], label=f"{a} (footprint overlap)")
        for ax, metric in ((ax_c, "convergence"), (ax_x, "collisions")):
            paper = PAPER[metric].get(a) if with_paper else None
            px = sorted(n for n in (paper or {}) if n in ns)
            if px:
                ax.plot(px, [paper[n] for n in px], "x--", color=col[a], alpha=0.8, label=f"{a} (paper)")
    for ax in (ax_c, ax_x):
        ax.set_ylim(-3, 103)
    for ax in (ax_d, ax_c, ax_x):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=2)
    ax_x.set_xticks(ns)
    ax_x.set_xlabel("number of agents N")
    # a few wandering runs must not flatten every box: clip the axis, not the data
    return _dbar_range(cells, paper_dbar)


def plot_fig9(rows: Sequence[dict], path, title: Optional[str] = None) -> Path:
    """Draw Fig 9 to ``path``: a column of three panels (D-bar boxes, convergence, virtual collisions
    vs N) per scene family.

    Our results are solid (boxes; lines with a marker of each law's own, shifted sideways a
    little per law so that equal rates stay visible); beside the ``paper`` family, the paper's
    curves dashed with crosses in the same colour, its D-bar medians stars. Overlap rates are dotted
    where any is non-zero. The D-bar axis fits the boxes (1st to 95th percentile) and the stars.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..plotting import save_atomically

    families = by_family(rows)
    fig, axes = plt.subplots(3, len(families), figsize=(9 * len(families), 11), sharex="col", sharey="row",
                             squeeze=False)
    ranges = []
    for k, (family, family_rows) in enumerate(families.items()):
        ranges.append(_panels(axes[:, k], family_rows, with_paper=family == PAPER_SCENES))
        runs = sorted({c.runs for c in aggregate(family_rows).values()})
        note = "; dashed: paper" if family == PAPER_SCENES else ""
        axes[0, k].set_title(f"scenes '{family}' ({'/'.join(map(str, runs))} per point{note})", fontsize=10)
    ranges = [r for r in ranges if math.isfinite(r[0])]
    if ranges:  # one scale per row, so the families compare at a glance
        axes[0, 0].set_ylim(min(r[0] for r in ranges), max(r[1] for r in ranges))
    axes[0, 0].set_ylabel("relative distance D-bar (Eq 17)")
    axes[1, 0].set_ylabel("convergence rate [%]")
    axes[2, 0].set_ylabel("virtual collision rate [%]")
    fig.suptitle(title or "Fig 9 reproduction, per scene family", fontsize=11)
    fig.tight_layout()
    try:
        return save_atomically(fig, path, dpi=110)
    finally:
        plt.close(fig)


def _distinct(sessions: Sequence[dict], key: str) -> str:
    """The values of ``key`` over the sessions (recorded when each ran), joined; 'not recorded' if none."""
    values = list(dict.fromkeys(str(s[key]) for s in sessions if s.get(key)))
    return "; ".join(values) if values else "not recorded"


def _pct(v: float) -> str:
    return f"{v:.0f}"


def _rate_table(cells, algs, ns, attr: str, paper_metric: Optional[str]) -> list[str]:
    head = "| N | " + " | ".join(algs) + " |"
    lines = [head, "|---:|" + "---:|" * len(algs)]
    for n in ns:
        parts = []
        for a in algs:
            c = cells.get((a, n))
            if c is None:
                parts.append("")
                continue
            text = _pct(getattr(c, attr))
            paper = PAPER.get(paper_metric, {}).get(a, {}).get(n) if paper_metric else None
            if paper is not None:
                flag = " **!**" if abs(getattr(c, attr) - paper) > DIFF_POINTS else ""
                text += f" ({paper:.0f}){flag}"
            parts.append(text)
        lines.append(f"| {n} | " + " | ".join(parts) + " |")
    return lines


def _dbar_tables(rows: Sequence[dict], cells, algs, ns, with_paper: bool) -> list[str]:
    out = ["| N | " + " | ".join(algs) + " |", "|---:|" + "---:|" * len(algs)]
    for n in ns:
        parts = []
        for a in algs:
            c = cells.get((a, n))
            if c is None or not c.dbar.size:
                parts.append("")
                continue
            lo, hi = c.dbar_iqr
            text = f"{c.dbar_median:.3f} [{lo:.2f}, {hi:.2f}] n={c.dbar.size}"
            paper = PAPER_DBAR_MEDIAN.get(a, {}).get(n) if with_paper else None
            if paper is not None:
                text += f" (paper {paper:.3f})"
            parts.append(text)
        out.append(f"| {n} | " + " | ".join(parts) + " |")
    out += [
        "",
        "D-bar of the converged runs only, median (unconverged runs count their whole path until the step "
        "budget ends, which dominates the table above when agents keep moving without arriving):",
        "",
        "| N | " + " | ".join(algs) + " |",
        "|---:|" + "---:|" * len(algs),
    ]
    for n in ns:
        parts = []
        for a in algs:
            d = [r["relative_distance"] for r in rows if r["law"] == a and r["n_agents"] == n
                 and r["converged"] and not _failure(r) and math.isfinite(r["relative_distance"])]
            parts.append(f"{np.median(d):.3f} n={len(d)}" if d else "")
        out.append(f"| {n} | " + " | ".join(parts) + " |")
    return out + _paired_dbar_table(rows, algs, ns)


#: The laws of the paper's D-bar claim (Sec VII-D: drag-HDSM shortens the paths of HDSM), compared on
#: the same scenes; soft-hdsm (drag-hdsm without its drag heading) separates the two changes.
PAIRED_DBAR_LAWS = ("hdsm", "soft-hdsm", "drag-hdsm")


def _paired_dbar_table(rows: Sequence[dict], algs, ns) -> list[str]:
    laws = [a for a in PAIRED_DBAR_LAWS if a in algs]
    if len(laws) < 2 or "drag-hdsm" not in laws:
        return []
    others = [a for a in laws if a != "drag-hdsm"]
    names = " and ".join([", ".join(laws[:-1]), laws[-1]])
    out = ["", f"D-bar paired on the same scenes: the scenes where {names} all converged without a collision; "
           "median D-bar of each, and the median of drag-hdsm's D-bar over each one's, scene by scene:",
           "", "| N | scenes | " + " | ".join(laws) + " | " + " | ".join(f"drag-hdsm / {a}" for a in others) + " |",
           "|---:|---:|" + "---:|" * (len(laws) + len(others))]
    for n in ns:
        runs = {}
        for r in rows:
            if r["n_agents"] == n and r["law"] in laws and r["converged"] and not _failure(r) \
                    and math.isfinite(r["relative_distance"]):
                runs.setdefault(r["scenario"], {})[r["law"]] = r["relative_distance"]
        both = [v for v in runs.values() if len(v) == len(laws)]
        if not both:
            out.append(f"| {n} | 0 |" + " |" * (len(laws) + len(others)))
            continue
        med = [f"{np.median([v[a] for v in both]):.3f}" for a in laws]
        ratio = [f"{np.median([v['drag-hdsm'] / v[a] for v in both]):.3f}" for a in others]
        out.append(f"| {n} | {len(both)} | " + " | ".join(med) + " | " + " | ".join(ratio) + " |")
    return out


def _inside_margin_note(rows: Sequence[dict]) -> list[str]:
    """One line on the scenes drawn with a control point inside another bed's margin (none: no line)."""
    scenes = sorted({(r["n_agents"], r["scenario"], r.get("scene_inside_margin", "")) for r in rows
                     if r.get("scene_inside_margin")})
    if not scenes:
        return []
    listed = ", ".join(f"N = {n} #{i} ({where})" for n, i, where in scenes)
    return [f"Scenes drawn with a control point already inside another bed's margin at the start or at the goals "
            f"(a collision at step 0 for every law, or goals no law reaches without one; counted as the authors "
            f"count them): {listed}.", ""]


def _kind_table(rows: Sequence[dict]) -> list[str]:
    """Per (law, kind of scene) of a family whose scenes have kinds (``rooms``): scenes, converged,
    virtual collisions, footprint overlaps (counts) and the smallest footprint-to-wall clearance."""
    kinds = list(dict.fromkeys(r.get("scene_kind", "") for r in rows))
    if kinds == [""]:
        return []
    out = ["### By kind of scene", "",
           "Counts of runs; the wall clearance is the smallest distance of a controlled footprint to a wall's "
           "surface over the runs (<= 0: contact, counted as an overlap).", "",
           "| law | kind | scenes | converged | virtual collisions | footprint overlaps | min wall clearance [m] |",
           "|---|---|---:|---:|---:|---:|---:|"]
    for law in _ordered(r["law"] for r in rows):
        for kind in [*kinds, "all"]:
            rs = [r for r in rows if r["law"] == law and kind in ("all", r.get("scene_kind", ""))]
            if not rs:
                continue
            conv = sum(r["converged"] and not _failure(r) for r in rs)
            walls = [r["min_wall_clearance_m"] for r in rs if math.isfinite(r.get("min_wall_clearance_m", math.nan))]
            clear = f"{min(walls):.3f}" if walls else "-"
            out.append(f"| {law} | {kind or '-'} | {len(rs)} | {conv} ({100.0 * conv / len(rs):.0f} %) | "
                       f"{sum(r['virtual_collision'] for r in rs)} | {sum(r['overlap'] for r in rs)} | {clear} |")
    return out + [""]


def _family_section(family: str, rows: Sequence[dict], description: str) -> list[str]:
    cells = aggregate(rows)
    algs = _ordered(a for a, _ in cells)
    ns = sorted({n for _, n in cells})
    paper = family == PAPER_SCENES
    runs = sorted({c.runs for c in cells.values()})
    head = [f"## Scenes '{family}'", "", f"{description}; {'/'.join(map(str, runs))} scenarios per point.", ""]
    if paper:
        head += ["Our value first, the paper's in brackets; **!** marks a difference above "
                 f"{DIFF_POINTS:.0f} points.", ""]
    else:
        head += ["Not the paper's scene distribution: its numbers are not shown beside these.", ""]
    return [
        *head,
        *_kind_table(rows),
        "### Convergence rate [%]",
        "",
        *_rate_table(cells, algs, ns, "convergence", "convergence" if paper else None),
        "",
        "### Virtual collision rate [%]",
        "",
        *_rate_table(cells, algs, ns, "virtual_collisions", "collisions" if paper else None),
        "",
        *_inside_margin_note(rows),
        "### Footprint overlap rate [%]",
        "",
        "Measured on what was simulated: runs stopped at their first virtual collision end there.",
        "",
        *_rate_table(cells, algs, ns, "overlaps", None),
        "",
        "### Position-only convergence rate [%]",
        "",
        "Every centre within the position tolerance at the end, heading ignored (ORCA controls no heading).",
        "",
        *_rate_table(cells, algs, ns, "position_convergence", None),
        "",
        "### Relative distance D-bar (Eq 17): median [IQR], runs counted",
        "",
        *_dbar_tables(rows, cells, algs, ns, paper),
        "",
    ]


def _family_comparison(families: dict[str, list[dict]]) -> list[str]:
    """Convergence side by side: a cell per (N, law) holding each family's rate."""
    cells = {f: aggregate(rs) for f, rs in families.items()}
    algs = _ordered(a for c in cells.values() for a, _ in c)
    ns = sorted({n for c in cells.values() for _, n in c})
    names = " / ".join(families)
    out = [f"## Convergence rate by scene family [%]: {names}", "",
           "| N | " + " | ".join(algs) + " |", "|---:|" + "---:|" * len(algs)]
    for n in ns:
        parts = []
        for a in algs:
            vals = [cells[f].get((a, n)) for f in families]
            parts.append(" / ".join("-" if c is None else _pct(c.convergence) for c in vals))
        out.append(f"| {n} | " + " | ".join(parts) + " |")
    return out + [""]


def summary_markdown(rows: Sequence[dict], *, command: str, sessions: Sequence[dict], fingerprint: dict,
                     figure: str = "fig9.png", timings: Optional[dict] = None,
                     descriptions: Optional[dict] = None) -> str:
    """The tables behind Fig 9 per scene family (the paper's numbers beside the ``paper`` family), and
    how they were made.

    Parameters
    ----------
    rows : typed results.csv rows. command : the command line shown. sessions, fingerprint : from
    campaign.json. timings : row key -> wall time of the simulation (s), from timings.csv.
    descriptions : scene family -> one line (campaign.json's ``scenes``).
    """
    timings = timings or {}
    descriptions = descriptions or {}
    families = by_family(rows)
    wall = sum(s.get("wall_s", 0.0) for s in sessions)
    sim_time: dict[str, float] = {}
    for key, seconds in timings.items():
        if math.isfinite(seconds):
            sim_time[key[1]] = sim_time.get(key[1], 0.0) + seconds
    out = [
        "# Fig 9 campaign: summary",
        "",
        f"![Fig 9]({figure})",
        "",
        f"- Command: `{command}`",
        f"- Version: {_distinct(sessions, 'version')}; result-code hash `{fingerprint.get('code', '?')}`",
        f"- Machine: {_distinct(sessions, 'machine')}",
        f"- Wall time: {wall:.0f} s ({wall / 60:.1f} min) for {len(rows)} simulations "
        f"in {len(sessions)} session(s)",
    ]
    for s in sessions:
        where = s.get("executor") or f"{s.get('workers', '?')} workers"
        out.append(f"  - {s.get('started', '?')}: {s.get('jobs', 0)} simulations "
                   f"({s.get('laws', '?')}) on {where}, {s.get('wall_s', 0):.0f} s"
                   + ("" if s.get("complete") else " (interrupted)") + f": `{s.get('command', '')}`")
    if sim_time:
        out.append("- Simulation time summed over runs (one core each, metrics excluded): "
                   + ", ".join(f"{a} {sim_time[a]:.0f} s" for a in _ordered(sim_time)))
    out += [
        f"- Seed {fingerprint.get('seed')}; step budget {fingerprint.get('max_steps') or 'the scenario default (1000)'}"
        "; dt 0.05 s",
        "",
        "Convergence counts only runs without the law's disqualifying event (a virtual collision; a "
        "footprint overlap for `orca`).",
        "",
    ]
    if len(families) > 1:
        out += _family_comparison(families)
    for family, family_rows in families.items():
        out += _family_section(family, family_rows, descriptions.get(family, f"scenes {family}"))
    return "\n".join(out)
