"""The neighbour table's compiled rules (agent/neighbours.py) against the array formulas they replaced:
which peers lag behind a state, and how a ward state is recorded."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from furniture_dsm.agent.neighbours import _lagging_slots, _observe_rows

NS = 1_000_000_000


def _lagging_reference(has, stamp, described, sends, seen, used, stamp_ns, since_ns, wait_for_descriptions):
    """The numpy rule of PeerTable._lag_mask before it was compiled."""
    current = has & (stamp >= stamp_ns)
    waited = has | sends | seen
    if since_ns is None:
        lag = np.where(described, waited & ~current, wait_for_descriptions & sends)
    else:
        lag = described & waited & ~current & has & (stamp >= since_ns)
    return np.flatnonzero(lag & used)


flags = st.lists(st.tuples(*[st.booleans()] * 5, st.integers(0, 6)), min_size=0, max_size=12)


@settings(max_examples=300, deadline=None)
@given(rows=flags, stamp_ns=st.integers(0, 6), since=st.one_of(st.none(), st.integers(0, 6)), wait=st.booleans())
def test_lagging_slots_is_the_array_rule(rows, stamp_ns, since, wait):
    cols = list(zip(*rows)) if rows else [()] * 6
    has, described, sends, seen, used = (np.array(c, bool) for c in cols[:5])
    stamp = np.array(cols[5], np.int64) * NS
    out = np.empty(len(rows), np.intp)
    n = _lagging_slots(has, stamp, described, sends, seen, used, stamp_ns * NS, since is not None,
                       0 if since is None else since * NS, wait, out)
    expected = _lagging_reference(has, stamp, described, sends, seen, used, stamp_ns * NS,
                                  None if since is None else since * NS, wait)
    np.testing.assert_array_equal(out[:n], expected)


@settings(max_examples=300, deadline=None)
@given(known=st.lists(st.tuples(st.booleans(), st.integers(0, 40)), min_size=1, max_size=10),
       data=st.data(), rewind_after=st.sampled_from([0.5, 2.0, np.inf]))
def test_observe_rows_is_the_array_rule(known, data, rewind_after):
    s = len(known)
    has = np.array([k[0] for k in known])
    stamp = np.array([k[1] for k in known], np.int64) * (NS // 10)
    m = data.draw(st.integers(0, s))
    slots = np.array(data.draw(st.permutations(range(s)))[:m], np.intp)
    rows = np.arange(m, dtype=np.intp)
    stamps_in = np.array(data.draw(st.lists(st.integers(0, 40), min_size=m, max_size=m)), np.int64) * (NS // 10)
    pose_in, twist_in = np.random.default_rng(m).normal(size=(2, max(m, 1), 3))[:, :m]
    # the reference: observe_ward's array operations before they were compiled
    old = stamp[slots]
    older = has[slots] & (stamps_in < old)
    rewound = older & ((old - stamps_in) / NS > rewind_after)
    take = ~older | rewound
    want = (has.copy(), stamp.copy(), np.zeros((s, 3)), np.zeros((s, 3)))
    fresh_expected = not want[0][slots[take]].all()
    want[0][slots[take]] = True
    want[1][slots[take]] = stamps_in[take]
    want[2][slots[take]] = pose_in[take]
    want[3][slots[take]] = twist_in[take]
    got = (has.copy(), stamp.copy(), np.zeros((s, 3)), np.zeros((s, 3)))
    seen = np.zeros(s, bool)
    out = np.empty(m, np.intp)
    taken, n_older, n_rewound, fresh = _observe_rows(rows, slots, stamps_in, pose_in, twist_in, got[0], seen,
                                                     got[1], got[2], got[3], rewind_after, out)
    for a, b in zip(got, want):
        np.testing.assert_array_equal(a, b)
    assert taken == int(take.sum()) and n_older == int((older & ~rewound).sum())
    assert sorted(out[:n_rewound].tolist()) == np.flatnonzero(rewound).tolist()
    assert fresh == bool(fresh_expected) and seen[slots[take]].all()
