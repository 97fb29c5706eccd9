"""furniture_dsm.sources: each topic is taken from one publisher; a silent or departed one is replaced."""

from __future__ import annotations

import math

from furniture_dsm.sources import ACCEPT, FIRST, FOREIGN, REBOUND, Claimants, SourceTable, choose

A, B, C = b"a" * 16, b"b" * 16, b"c" * 16


def test_first_publisher_binds_and_others_are_foreign_while_it_speaks():
    t = SourceTable(timeout_s=3.0)
    assert t.check("/x", A, 0.0) == FIRST and t.bound("/x") == A
    for k in range(1, 50):  # an intruder at 100 Hz beside the bound publisher at 20 Hz
        assert t.check("/x", B, k * 0.01) == FOREIGN
        if k % 5 == 0:
            assert t.check("/x", A, k * 0.01) == ACCEPT
    assert t.foreign == {"/x": {B: 49}} and t.foreign_total() == 49 and t.bound("/x") == A


def test_a_silent_publisher_is_replaced_after_the_timeout():
    t = SourceTable(timeout_s=3.0)
    t.check("/x", A, 0.0)
    assert t.check("/x", B, 2.9) == FOREIGN  # A silent 2.9 s: still bound
    assert t.check("/x", B, 3.1) == REBOUND and t.bound("/x") == B and t.rebinds == {"/x": 1}
    assert t.check("/x", A, 3.2) == FOREIGN  # the old one, back, is now the foreign one


def test_a_publisher_that_left_the_graph_is_replaced_after_the_grace():
    t = SourceTable(timeout_s=math.inf, graph_grace_s=2.0)
    t.check("/x", A, 0.0)
    asked = []

    def present():
        asked.append(1)
        return [B]  # A is gone

    assert t.check("/x", B, 1.0, present) == FOREIGN  # bound 1 s ago: the graph may not know A yet
    assert not asked
    assert t.check("/x", B, 2.5, present) == REBOUND and asked
    assert t.check("/x", C, 3.0, lambda: [B, C]) == FOREIGN  # B is there: C is foreign


def test_bind_announces_the_publisher_and_per_call_timeouts():
    t = SourceTable(timeout_s=3.0)
    t.bind("/cmd", C, 0.0)
    assert t.check("/cmd", C, 1.0) == ACCEPT and t.silent_s("/cmd", 1.5) == 0.5
    assert not t.replaceable("/cmd", 100.0, timeout_s=math.inf)  # e.g. before a run starts
    assert t.replaceable("/cmd", 100.0)
    t.forget("/cmd")
    assert t.bound("/cmd") is None and t.silent_s("/cmd", 0.0) == math.inf
    assert t.check("/cmd", A, 101.0) == FIRST



def test_choose_prefers_a_verified_publisher_at_once():
    never = lambda: False  # noqa: E731 - the bound one never goes silent here
    # a stranger described bed2 before bed2's agent did: the agent's (verified) description takes over
    assert choose(A, [A, B], lambda g: g == B, never) == B
    # the agent's description first: a stranger's later one does not take over
    assert choose(B, [B, A], lambda g: g == B, never) == B
    assert choose(None, [A, B], lambda g: g == B, never) == B
    assert choose(None, [A, B], lambda g: False, never) == A  # nobody verified: the first heard
    # two of the same standing: the bound one stays until it is gone, then the newest other
    assert choose(A, [A, B, C], lambda g: True, never) == A
    assert choose(A, [A, B, C], lambda g: True, lambda: True) == C
    assert choose(B, [A, B, C], lambda g: g in (B, C), lambda: True) == C  # an unverified A never
    assert choose(A, [], lambda g: True, never) == A


def test_choose_verified_only_never_takes_an_unverified_publisher():
    """What the agents ask (``unverified=False``): a stranger heard first is not taken while the graph
    has not named the agent; the agent's own is, at once; the bound one stays as before."""
    never = lambda: False  # noqa: E731
    assert choose(None, [A, B], lambda g: False, never, unverified=False) is None
    assert choose(None, [A, B], lambda g: g == B, never, unverified=False) == B
    assert choose(B, [A, B], lambda g: g == B, lambda: True, unverified=False) == B  # the stranger never
    assert choose(B, [A, B, C], lambda g: g in (B, C), lambda: True, unverified=False) == C
    claims = Claimants()
    claims.add("bed2", A, "spoofed")
    assert claims.settle("bed2", "t", 0.0, lambda g: False, never, unverified=False) == (None, None, False)
    assert claims.unsettled() == ["bed2"]  # settled again later
    claims.add("bed2", B, "own")
    assert claims.settle("bed2", "t", 0.1, lambda g: g == B, never, unverified=False) == (B, None, True)
