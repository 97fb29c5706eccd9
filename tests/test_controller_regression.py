"""Regression of ``compute_twists`` against stored outputs (``tests/data/controller_regression.npz``).

The file holds random scenes (beds, round tables, mixes; n in {1, 3, 10}; swarm and single-agent
calls; invisible obstacles; overlaps, Gamma < 1; m = 0; see ``tests/data/make_controller_regression.py``,
which wrote it) with the outputs of every law. Any change of the kernels must reproduce them to 1e-12,
or regenerate the file on purpose and say so.

History: written first by the numpy implementation; regenerated when the law became compiled
per-equation kernels (numba), which reproduced the numpy outputs on all 123 scenes x 4 laws to
5e-9 (the worst case: an agent's centre on an obstacle's centre, weights ~1e12) and to 1e-10
elsewhere, with the same stop and safety flags everywhere. In crowded scenes one control point is
deep inside a margin (weight ~1e6) and the other is not, and the rigid-body fit (Eq 6) then turns a
1-ulp change of the control points' velocities into up to ~1e-7 of omega; so the stored outputs
belong to the numba, LLVM and libm that wrote them. Regenerated on 2026-12-24 for interpretation #44
(yield-hdsm's one-sided stop scales back instead of stopping where its projections leave a row
violated): yield-hdsm's outputs changed in 3 of the 123 scenes (swarm_rect_n10_medium,
swarm_mixed3_n10, swarm_mixed_n10_at_goal: one agent that stopped now moves), every other law's
and scene's output equal to 1e-12; the stored parameters gained the routing group.
"""

import json
from pathlib import Path

import numpy as np
import pytest

from furniture_dsm.law import Bodies, Command, compute_twists
from furniture_dsm.law import params_from_dict

DATA = Path(__file__).resolve().parent / "data" / "controller_regression.npz"
ATOL = 1e-12


def _load():
    with np.load(DATA) as z:
        return {k: z[k] for k in z.files}


_DATA = _load()
SCENES = [str(s) for s in _DATA["scenes"]]
LAW_NAMES = [str(a) for a in _DATA["algorithms"]]  # the file's key keeps the old spelling


def unpack_bodies(a: np.ndarray) -> Bodies:
    """Inverse of ``make_controller_regression.pack_bodies``."""
    n = a.shape[0]
    k = (a.shape[1] - 15) // 2
    cp_end = 11 + 2 * k
    return Bodies(
        pose=a[:, 0:3].copy(),
        twist=a[:, 3:6].copy(),
        kernel=np.zeros(n, np.int64),
        shape_params=a[:, 6:9].copy(),
        margin=a[:, 9].copy(),
        priority=a[:, 10].copy(),
        control_points=a[:, 11:cp_end].reshape(n, k, 2).copy(),
        drag_factor=a[:, cp_end].copy(),
        long_axis_yaw=a[:, cp_end + 1].copy(),
        symmetric=a[:, cp_end + 2] > 0.5,
        drag_symmetry=a[:, cp_end + 3].copy(),
    )


def _scene(name):
    agents = unpack_bodies(_DATA[f"{name}__agents"])
    obstacles = unpack_bodies(_DATA[f"{name}__obstacles"])
    params = params_from_dict(json.loads(str(_DATA["params"][int(_DATA[f"{name}__params"])])))
    return agents, _DATA[f"{name}__goals"], obstacles, _DATA[f"{name}__visible"], params


def test_data_covers_the_cases():
    """The stored scenes include what the optimised code must not break."""
    prefixes = {s.split("_")[0] for s in SCENES}
    assert {"swarm", "single", "empty"} <= prefixes
    assert {"hdsm", "drag-hdsm", "safe-hdsm"} <= set(LAW_NAMES)
    sizes = {len(_DATA[f"{s}__goals"]) for s in SCENES}
    assert {1, 3, 10} <= sizes
    mins = np.concatenate([_DATA[f"{s}__expected"][0, :, 5] for s in SCENES])
    assert np.any(mins < 1.0) and np.any(np.isinf(mins)) and np.any((mins > 1.0) & np.isfinite(mins))
    ks = {(~np.isnan(unpack_bodies(_DATA[f"{s}__agents"]).control_points[..., 0])).sum(1).min() for s in SCENES}
    assert 1 in ks and 2 in ks  # circles (1 point, NaN-padded next to beds) and beds
    assert any(not _DATA[f"{s}__visible"].all() for s in SCENES if _DATA[f"{s}__visible"].size)
    assert any(_DATA[f"{s}__obstacles"].shape[0] == 0 for s in SCENES)


@pytest.mark.parametrize("name", SCENES)
def test_compute_twists_matches_reference(name):
    agents, goals, obstacles, visible, params = _scene(name)
    expected = _DATA[f"{name}__expected"]
    for i, law in enumerate(LAW_NAMES):
        with np.errstate(divide="ignore", invalid="ignore"):  # "coincident": Gamma = 0 at a centre
            cmd = compute_twists(agents, goals, obstacles, visible, params, law)
        assert isinstance(cmd, Command)
        n = len(agents)
        assert cmd.twist.shape == (n, 3) and cmd.twist.dtype == float
        assert cmd.emergency_stop.shape == (n,) and cmd.emergency_stop.dtype == bool
        assert cmd.safety_active.shape == (n,) and cmd.safety_active.dtype == bool
        assert cmd.min_gamma.shape == (n,)
        exp = expected[i]
        np.testing.assert_allclose(cmd.twist, exp[:, :3], rtol=0, atol=ATOL, err_msg=f"{law} twist")
        np.testing.assert_array_equal(cmd.emergency_stop, exp[:, 3] > 0.5, err_msg=f"{law} emergency_stop")
        np.testing.assert_array_equal(cmd.safety_active, exp[:, 4] > 0.5, err_msg=f"{law} safety_active")
        np.testing.assert_allclose(cmd.min_gamma, exp[:, 5], rtol=0, atol=ATOL, err_msg=f"{law} min_gamma")
