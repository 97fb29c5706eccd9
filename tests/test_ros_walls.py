"""The walls on ROS (furniture_msgs/Walls, furniture_dsm.ros.walls): the message round-trips every
wall through rclpy's serialization and through a bag's typestore (rosbags), and every bad field is
refused whole with one line naming it."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from rclpy.serialization import deserialize_message, serialize_message

from furniture_dsm.errors import ConfigError
from furniture_dsm.law.walls import Wall
from furniture_dsm.ros import walls as rw
from furniture_msgs.msg import Walls

ROOM = Wall([(0.0, 0.0), (10.0, 0.0), (10.0, 6.0), (0.0, 6.0), (0.0, 0.0)], 0.2, 0.9)
DOOR_POST = Wall([(4.0, 0.0), (4.0, 2.2)], 0.1, 0.5)

point = st.tuples(st.floats(-50, 50), st.floats(-50, 50))
wall = st.builds(lambda pts, t, m: Wall(pts, t, m),
                 st.lists(point, min_size=2, max_size=6).filter(lambda p: all(a != b for a, b in zip(p, p[1:]))),
                 st.floats(0.01, 1.0), st.floats(0.0, 2.0))


@settings(max_examples=40, deadline=None)
@given(st.lists(wall, max_size=5))
def test_walls_round_trip_through_the_wire(walls):
    back = deserialize_message(serialize_message(rw.walls_msg(walls, 7)), Walls)
    assert rw.walls_from_msg(back) == tuple(walls)


def test_walls_round_trip_through_a_bags_typestore():
    from furniture_sim.bag.types import deserialize, serialize  # rosbags, the bag's reader

    msg = rw.walls_msg([ROOM, DOOR_POST], 1_000_000_000)
    raw = serialize_message(msg)
    back = deserialize(rw.WALLS_TYPE, bytes(raw))
    assert rw.walls_from_msg(back) == (ROOM, DOOR_POST)
    assert rw.walls_from_msg(deserialize(rw.WALLS_TYPE, serialize(rw.WALLS_TYPE, back))) == (ROOM, DOOR_POST)


def test_no_walls_is_an_empty_message():
    msg = rw.walls_msg([])
    assert list(msg.start) == [0] and rw.walls_from_msg(msg) == ()


def _bad(**change):
    msg = rw.walls_msg([ROOM, DOOR_POST])
    for key, value in change.items():
        if key == "frame":
            msg.header.frame_id = value
        else:
            setattr(msg, key, value)
    return msg


@pytest.mark.parametrize("change, field", [
    (dict(frame="odom"), "header.frame_id"),
    (dict(x=[0.0] * 6), "x"),
    (dict(start=[0, 5]), "start"),
    (dict(start=[1, 5, 7]), "start"),
    (dict(start=[0, 6, 7]), "start"),
    (dict(thickness=[0.2]), "thickness"),
    (dict(margin=[0.9, 0.5, 0.1]), "margin"),
    (dict(thickness=[0.2, -0.1]), "walls[1].thickness"),
    (dict(margin=[0.9, 1e6]), "margin[1]"),
    (dict(x=[0.0, 10.0, 10.0, 0.0, 0.0, 4.0, float("nan")]), "x"),
    (dict(x=[0.0, 10.0, 10.0, 0.0, 0.0, 4.0, 1e9]), "x"),
    (dict(x=[0.0, 0.0, 10.0, 0.0, 0.0, 4.0, 4.0], y=[0.0, 0.0, 6.0, 6.0, 0.0, 0.0, 2.2]), "walls[0].points[1]"),
])
def test_a_bad_walls_message_is_refused_whole_with_its_field(change, field):
    with pytest.raises(ConfigError) as exc:
        rw.walls_from_msg(_bad(**change), "/ward/walls")
    assert exc.value.field == field, str(exc.value)
    assert str(exc.value).startswith(f"/ward/walls: {field}: ") and "\n" not in str(exc.value)


def test_markers_draw_every_segment_and_its_margin_in_map():
    markers = rw.wall_markers([ROOM, DOOR_POST]).markers
    assert len(markers) == 2 * (4 + 1)
    assert {m.ns for m in markers} == {"walls", "wall_margins"} and {m.header.frame_id for m in markers} == {"map"}
    body = next(m for m in markers if m.ns == "walls" and m.id == 4)  # the door post
    xs = np.array([p.x for p in body.points])
    assert xs.min() == pytest.approx(4.0 - 0.05, abs=1e-9) and xs.max() == pytest.approx(4.0 + 0.05, abs=1e-9)


def _grey_pixels(path) -> int:
    from PIL import Image

    img = Image.open(path)
    img.seek(img.n_frames - 1)
    rgb = np.asarray(img.convert("RGB")).reshape(-1, 3).astype(int)
    return int(np.sum(np.all(np.abs(rgb - 115) <= 6, axis=1)))  # the walls' grey (0.45)


def test_the_replays_gif_draws_the_walls(repo_root, tmp_path):
    """Every picture draws the walls: the replay's GIF of a corridor run has the walls' grey, the same
    run with its walls left out has none of it."""
    import dataclasses

    from furniture_dsm.law import load_params
    from furniture_dsm.scenario import load_scenario
    from furniture_sim.replay import animate_trajectory
    from furniture_sim.simulator import simulate

    traj = simulate(load_scenario(repo_root / "config" / "scenarios" / "corridor.yaml"), load_params(),
                    max_steps=20).trajectory
    with_walls = animate_trajectory(traj, tmp_path / "walls.gif", max_frames=3)
    without = animate_trajectory(dataclasses.replace(traj, walls=()), tmp_path / "none.gif", max_frames=3)
    grey, none = _grey_pixels(with_walls), _grey_pixels(without)
    assert grey > 1000 and grey > 10 * none, (grey, none)  # (a few anti-aliased pixels match by chance)
