"""The hospital ward of Fig 8 at any size: two facing rows of bays, every bed moves along the ring.

``config/scenarios/ward.yaml`` is this ward with ten beds: 2 m x 1 m beds (margin 0.9 m) in two
rows of bays 2.2 m apart, heads to the walls (rows at y = +-3 m, yaw pi/2), every bed moving
three bays along the ring (the top row to the right, round the end, the bottom row to the left,
round the other end). With more beds the rows get longer (a larger room, the same density and
the same manoeuvres: three beds cross the 6 m aisle at each end, the others pass their
neighbours along the rows), so a run takes about as long at 100 beds as at 10.
"""

from __future__ import annotations

import math

from furniture_dsm.scenario import DEFAULT_DT, Scenario, scenario_from_dict

__all__ = ["BAY_SPACING_M", "ROW_Y_M", "SHIFT_BAYS", "ward_scenario_dict", "ward_scenario"]

#: Distance between neighbouring bays of a row (m).
BAY_SPACING_M = 2.2
#: The rows lie at y = +-this (m).
ROW_Y_M = 3.0
#: Every bed moves this many bays along the ring.
SHIFT_BAYS = 3
#: Steps of a run: 50 s at dt = 0.05 s, about twice what the ten-bed ward takes.
MAX_STEPS = 1000
BED = dict(shape="rectangle", length=2.0, width=1.0, margin=0.9)


def _bay(k: int, per_row: int) -> list:
    """Pose [x, y, yaw] of ring position ``k``: 0 .. per_row - 1 the top row left to right, then
    the bottom row right to left."""
    x0 = -BAY_SPACING_M * (per_row - 1) / 2.0
    if k < per_row:
        x, y = x0 + BAY_SPACING_M * k, ROW_Y_M
    else:
        x, y = x0 + BAY_SPACING_M * (2 * per_row - 1 - k), -ROW_Y_M
    return [round(x, 6), y, math.pi / 2.0]


def ward_scenario_dict(n: int, *, shift: int = SHIFT_BAYS, dt: float = DEFAULT_DT, max_steps: int = MAX_STEPS,
                       law: str = "safe-hdsm") -> dict:
    """The scenario mapping of a ward of ``n`` beds (even, >= 2 * ``shift`` + 2): ``bed1`` .. ``bed<n>``,
    bed ``i`` from ring position ``i - 1`` to ``i - 1 + shift`` (mod n)."""
    if n % 2 or n < 2 * shift + 2:
        raise ValueError(f"n: a ward has an even number of beds >= {2 * shift + 2}, got {n}")
    per_row = n // 2
    agents = [dict(name=f"bed{k + 1}", **BED, start=_bay(k, per_row), goal=_bay((k + shift) % n, per_row))
              for k in range(n)]
    return dict(dt=dt, max_steps=int(max_steps), law=law, agents=agents)


def ward_scenario(n: int, **kwargs) -> Scenario:
    """:func:`ward_scenario_dict`, validated into a :class:`Scenario`."""
    return scenario_from_dict(ward_scenario_dict(n, **kwargs), source=f"ward({n})")
