"""law.inputs: the law's input bounds at every door agree with the law's own check (plausible)."""

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from furniture_dsm.errors import ConfigError
from furniture_dsm.law import Bodies, Circle, Params, Rectangle
from furniture_dsm.law.layout import pack_params
from furniture_dsm.law.stages import plausible
from furniture_dsm.law.inputs import check_body, check_state

P = Params()
INPUTS = P.inputs
# values inside, on and beyond each bound (and absurd ones)
position = st.sampled_from([0.0, 3.0, -9999.0, 1e4, 1.0001e4, -2e4, 1e300])
yaw = st.sampled_from([0.0, -3.0, 1e4, 1.0001e4, -5e4])
speed = st.sampled_from([0.0, 0.5, 49.0, 50.0, 51.0, 1e9])
size = st.sampled_from([0.05, 0.5, 2.0, 99.0, 100.0, 101.0, 1e6])
priority = st.sampled_from([1e-300, 1e-10, 1e-9, 0.01, 1.0, 100.0, 1e9, 1.1e9, 1e10])


@st.composite
def bodies(draw):
    if draw(st.booleans()):
        fp = Rectangle(draw(size), draw(size), draw(st.sampled_from([0.0, 0.3, 100.0, 150.0])),
                       control_points=((draw(st.sampled_from([0.0, 0.4, 100.0, 120.0])), 0.0),))
    else:
        fp = Circle(draw(size), draw(st.sampled_from([0.0, 0.6, 100.0, 101.0])))
    pose = [draw(position), draw(position), draw(yaw)]
    twist = [draw(speed), 0.0, draw(speed) * draw(st.sampled_from([1.0, -1.0]))]
    return fp, draw(priority), pose, twist


def _passes(fn, *args) -> bool:
    try:
        fn(*args)
    except ConfigError as exc:
        assert str(exc).startswith("x.yaml: bed2.") and len(str(exc).splitlines()) == 1, str(exc)
        return False
    return True


@settings(max_examples=300, deadline=None)
@given(bodies())
def test_the_doors_check_exactly_what_the_law_accepts(body):
    """A hypothesis test over descriptions and states with every field in, on and beyond its bound:
    check_body and check_state pass exactly when the law's own plausible() does."""
    fp, prio, pose, twist = body
    ok = _passes(check_body, fp, prio, INPUTS, "x.yaml", "bed2.") and _passes(check_state, pose, twist, INPUTS,
                                                                             "x.yaml", "bed2.")
    row = Bodies.from_shapes([fp], [pose], [twist], priority=[prio]).packed[0]
    assert ok == plausible(row, pack_params(P))


@pytest.mark.parametrize("field, call", [
    ("priority", lambda: check_body(Circle(0.3, 0.5), 1e10, INPUTS, "s", "")),
    ("priority", lambda: check_body(Circle(0.3, 0.5), 1e-300, INPUTS, "s", "")),
    ("dimensions", lambda: check_body(Rectangle(300.0, 1.0, 0.5), 1.0, INPUTS, "s", "")),
    ("margin", lambda: check_body(Circle(0.3, 500.0), 1.0, INPUTS, "s", "")),
    ("position", lambda: check_state([2e4, 0.0, 0.0], [0.0, 0.0, 0.0], INPUTS, "s", "")),
    ("yaw", lambda: check_state([0.0, 0.0, 1e5], [0.0, 0.0, 0.0], INPUTS, "s", "")),
    ("twist", lambda: check_state([0.0, 0.0, 0.0], [float("nan"), 0.0, 0.0], INPUTS, "s", "")),
])
def test_each_bound_names_its_field(field, call):
    with pytest.raises(ConfigError, match=rf"^s: {field}: "):
        call()


@pytest.mark.parametrize("value", [1.0000001, 5.0])
def test_a_priority_range_that_makes_no_sense_is_refused(value):
    """inputs.priority_range: 1.0000001 was accepted and every neighbour then failed the law's check."""
    from furniture_dsm.law import params_from_dict

    with pytest.raises(ConfigError, match=r"inputs\.priority_range: must be >= 10"):
        params_from_dict({"inputs": {"priority_range": value}}, "p.yaml")
