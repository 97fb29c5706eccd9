"""``furniture-replay BAG``: draw a recorded run, convert it to a trajectory ``.npz``, or republish it.

    furniture-replay out/runs/ward --png ward.png --gif ward.gif --npz ward.npz
    furniture-replay out/runs/ward --republish --rate 2      # like `ros2 bag play -r 2`
    furniture-replay out/runs/ward --republish --delay 1     # give subscribers a second to match

The bag is read without rclpy (:func:`furniture_sim.bag.read_bag`, rosbags' deserializer); only
``--republish`` needs a ROS 2 middleware. A bag written by ``sim_node`` holds ``/scenario`` and every
body's odometry, from which :func:`trajectory_from_bag` rebuilds the exact trajectory of the run
(the ``.npz`` format of :class:`~furniture_sim.simulator.Trajectory`). A bag without ``/scenario`` is
read from the agents' descriptions, odometry and goals instead.

Exit status: 0 on success, 2 with one line ``error: ...`` on bad input. Every output path (``--png``,
``--gif``, ``--npz``) is checked before the bag is read (:func:`furniture_sim.outputs.check_output_file`);
each output is written atomically, and a failed write (a full disk) is one line too, with no
temporary file left behind.
"""

from __future__ import annotations

import argparse
import importlib
import math
import sys
import time
from collections import defaultdict
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from furniture_dsm.law import body_to_map_twist
from furniture_dsm.law import quaternion_yaw
from furniture_dsm.errors import ConfigError, parse_yaml

from .outputs import atomic_output, check_output_file, error_line, run_tool, writing
from .simulator import Trajectory

__all__ = ["trajectory_from_bag", "trajectory_and_report", "load_bag_trajectory", "params_from_bag",
           "animate_trajectory", "bag_messages", "republish", "main"]

NS_PER_S = 1_000_000_000


def _stamp_ns(stamp) -> int:
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def _read_messages(path):
    from .bag import read_bag

    it = read_bag(path)
    messages = list(it)
    messages.sort(key=lambda m: m.log_time_ns)
    return messages, it.report


def bag_messages(path) -> list:
    """Every message of the bag (:class:`furniture_sim.bag.BagMessage`), in log-time order.

    A bag whose recorder was killed (not finalized) yields what it recovers: every complete chunk.
    """
    return _read_messages(path)[0]


def _split(topic: str) -> tuple[Optional[str], str]:
    parts = topic.split("/")
    if len(parts) == 3 and parts[0] == "" and parts[1]:
        return parts[1], parts[2]
    return None, topic


def trajectory_from_bag(path) -> Trajectory:
    """Rebuild the run's :class:`Trajectory` from a bag (see :func:`trajectory_and_report`)."""
    return trajectory_and_report(path)[0]


def trajectory_and_report(path):
    """``(Trajectory, BagReadReport)``: the run rebuilt from a bag, and how the bag was read.

    A killed recording (``report.finalized`` False) gives the trajectory up to the last stamp
    whose every odometry was recovered.

    Row k is the state of stamp k (every body's odometry of that stamp) and the twists applied from
    it: for a controlled body the twist its odometry carries at stamp k + 1 (the simulator publishes
    the twist applied during the previous step) and, for the last row, its last command of stamp k;
    for an uncontrolled body the twist of its own odometry at k. Goals: the last ``/<name>/goal``,
    else the scenario's. Exact (to the conversions' rounding) for lockstep runs.

    Raises
    ------
    ValueError
        The bag holds no odometry.
    """
    odom, last_cmd, goals, descriptions, scenario, walls, report = _collect(path)
    if not odom:
        raise ValueError(f"{path}: no /<name>/odom messages in the bag")
    names, footprints, priority, controlled, default_goal = _bodies(odom, last_cmd, descriptions, scenario)
    if not names or any(n not in odom for n in names):
        missing = [n for n in names if n not in odom] or ["every body"]
        raise ValueError(f"{path}: no odometry for {', '.join(missing)}")
    stamps = sorted(set.intersection(*(set(odom[n]) for n in names)))
    pose, twist = _rows(odom, last_cmd, names, controlled, stamps)
    goal = np.array([goals.get(n, default_goal[n]) for n in names], float).reshape(len(names), 3)
    if walls is None:
        walls = () if scenario is None else scenario.walls
    return Trajectory.from_footprints(footprints, names, goal, priority, controlled,
                                      np.asarray(stamps, float) / NS_PER_S, pose, twist, walls=walls), report


def _collect(path):
    """The bag's odometry (name -> stamp ns -> (pose, map twist)), last commands (name -> log time ns ->
    body twist), goals, descriptions, scenario and walls (the last ``/ward/walls``, what the agents were
    given; None without), and the read report (corrupt messages skipped and counted, never a traceback
    or a NaN in the trajectory)."""
    from furniture_dsm.law.walls import walls_from_arrays
    from furniture_dsm.ros.walls import WALLS_TOPIC
    from furniture_dsm.scenario import scenario_from_dict

    from .bag import deserialize

    odom: dict[str, dict[int, tuple]] = defaultdict(dict)
    last_cmd: dict[str, dict[int, np.ndarray]] = defaultdict(dict)  # per body: log time -> the last command
    goals: dict[str, np.ndarray] = {}
    descriptions: dict[str, object] = {}
    scenario = walls = None
    messages, report = _read_messages(path)
    for m in messages:
        name, leaf = _split(m.topic)
        if m.topic == WALLS_TOPIC:
            try:
                msg = deserialize(m.msgtype, m.cdr, m.definition)
                walls = walls_from_arrays(msg.start, msg.x, msg.y, msg.thickness, msg.margin, f"{path}:{m.topic}")
            except Exception:  # noqa: BLE001 - a corrupt or invalid recorded message: skipped and counted
                report.skipped_messages += 1
            continue
        if m.topic == "/scenario":
            scenario = scenario_from_dict(parse_yaml(deserialize(m.msgtype, m.cdr, m.definition).data,
                                                     f"{path}:/scenario"), f"{path}:/scenario")
            continue
        if name is None or leaf not in ("odom", "cmd_vel", "goal", "description"):
            continue
        try:
            msg = deserialize(m.msgtype, m.cdr, m.definition)
            if leaf == "odom":
                p = msg.pose.pose
                yaw = quaternion_yaw(p.orientation)
                t = msg.twist.twist
                twist = body_to_map_twist(np.array([t.linear.x, t.linear.y, t.angular.z]), yaw)
                pose = np.array([p.position.x, p.position.y, yaw])
                if not (np.all(np.isfinite(pose)) and np.all(np.isfinite(twist))):
                    raise ValueError("non-finite odometry")
                odom[name][_stamp_ns(msg.header.stamp)] = (pose, twist)
            elif leaf == "cmd_vel":
                last_cmd[name][m.log_time_ns] = np.array([msg.linear.x, msg.linear.y, msg.angular.z])
            elif leaf == "goal":
                g = msg.pose
                goals[name] = np.array([g.position.x, g.position.y, quaternion_yaw(g.orientation)])
            else:
                descriptions[name] = msg
        except Exception:  # noqa: BLE001 - any decoding failure of recorded bytes means a corrupt message
            report.skipped_messages += 1
    return odom, last_cmd, goals, descriptions, scenario, walls, report


def _bodies(odom, last_cmd, descriptions, scenario):
    """``(names, footprints, priorities, controlled, default goals)``: the scenario's bodies, or without
    one those with odometry and a description (controlled: those commanded; goal: the last pose)."""
    if scenario is not None:
        names = scenario.names
        specs = {a.name: a for a in scenario.agents}
        return (names, [specs[n].footprint for n in names], [specs[n].priority for n in names],
                [specs[n].controlled for n in names], {n: np.asarray(specs[n].goal, float) for n in names})
    from furniture_dsm.ros.convert import description_from_msg

    names = sorted(n for n in odom if n in descriptions)
    parsed = [description_from_msg(descriptions[n], n, f"/{n}/description") for n in names]
    return (names, [d.footprint for d in parsed], [d.priority for d in parsed], [n in last_cmd for n in names],
            {n: odom[n][max(odom[n])][0] for n in names})


def _rows(odom, last_cmd, names, controlled, stamps) -> tuple[np.ndarray, np.ndarray]:
    """``pose``, ``twist`` (T, N, 3): row k the state of stamp k and the twist applied from it (see
    :func:`trajectory_and_report`)."""
    n_rows, n_bodies = len(stamps), len(names)
    pose = np.zeros((n_rows, n_bodies, 3))
    twist = np.zeros((n_rows, n_bodies, 3))
    for j, n in enumerate(names):
        states = odom[n]
        for k, s in enumerate(stamps):
            pose[k, j] = states[s][0]
            if not controlled[j]:
                twist[k, j] = states[s][1]
            elif k + 1 < n_rows:
                twist[k, j] = states[stamps[k + 1]][1]
            elif s in last_cmd.get(n, {}):  # the answer to the last state (a stop after the run: 1 ns later)
                twist[k, j] = body_to_map_twist(last_cmd[n][s], pose[k, j, 2])
    return pose, twist


def load_bag_trajectory(bag: Path):
    """:func:`trajectory_and_report` for a command-line tool: every failure to read the bag (no
    ``.mcap`` file, no odometry, unreadable or undecodable bytes) as one-line :class:`ConfigError`
    naming the bag (furniture-replay, furniture-field)."""
    try:
        return trajectory_and_report(bag)
    except ConfigError:
        raise
    except UnicodeDecodeError as exc:
        raise ConfigError(str(bag), "", f"unreadable bag ({error_line(exc)})") from None
    except ValueError as exc:  # no odometry, no .mcap file: the message names the bag
        raise ConfigError("", "", str(exc)) from None
    except OSError as exc:
        if exc.filename is None and exc.strerror is None:  # the reader's own message ("no .mcap file in ...")
            raise ConfigError("", "", error_line(exc)) from None
        raise ConfigError(str(bag), "", f"cannot read bag ({error_line(exc)})") from None


def params_from_bag(path):
    """The control-law :class:`~furniture_dsm.params.Params` recorded on ``/params``, or None."""
    from furniture_dsm.law import params_from_dict

    from .bag import deserialize, read_bag

    for m in read_bag(path):
        if m.topic == "/params":
            source = f"{path}:/params"
            return params_from_dict(parse_yaml(deserialize(m.msgtype, m.cdr).data, source), source)
    return None


def animate_trajectory(traj: Trajectory, path, fps: int = 10, max_frames: int = 100,
                       title: Optional[str] = None) -> Path:
    """An animated GIF of the run: footprints, margins, trails and goals, at most ``max_frames`` frames.

    One frame every ``len(t) / max_frames`` steps (at least one step); the caption gives the
    simulated time. Written through a temporary file, like the PNG plots (removed if the write fails).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation, PillowWriter

    from .plotting import draw_walls, trajectory_footprints

    path = Path(path)
    fps_list = trajectory_footprints(traj)
    every = max(1, math.ceil(len(traj.t) / max_frames))
    frames = list(range(0, len(traj.t), every))
    if frames[-1] != len(traj.t) - 1:
        frames.append(len(traj.t) - 1)
    fig, ax = plt.subplots(figsize=(6.5, 5.5))
    cmap = plt.get_cmap("tab10")
    xy = traj.pose[..., :2]
    pad = 1.5 + 2.0 * max(f.enclosing_radius for f in traj.footprints)
    lo, hi = xy.reshape(-1, 2).min(0) - pad, xy.reshape(-1, 2).max(0) + pad
    if traj.walls:  # the whole room in the frame
        points = np.concatenate([w.points_array for w in traj.walls])
        lo, hi = np.minimum(lo, points.min(0) - 0.5), np.maximum(hi, points.max(0) + 0.5)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.set_xlabel("x [m] (map)")
    ax.set_ylabel("y [m] (map)")
    draw_walls(ax, traj.walls)
    artists = []
    for i, fp in enumerate(fps_list):
        col = cmap(i % 10)
        if traj.controlled[i]:
            g = fp.outline(traj.goal[i])
            ax.plot(np.r_[g[:, 0], g[0, 0]], np.r_[g[:, 1], g[0, 1]], ":", color=col, lw=1.0)
        body, = ax.fill([], [], color=col, alpha=0.7, lw=0)
        margin, = ax.plot([], [], "--", color=col, lw=0.7)
        trail, = ax.plot([], [], "-", color=col, lw=1.0)
        label = ax.text(0, 0, str(traj.names[i]), fontsize=7, ha="center", va="center")
        artists.append((fp, body, margin, trail, label))
    caption = ax.set_title("")

    def draw(k):
        for i, (fp, body, margin, trail, label) in enumerate(artists):
            p = traj.pose[k, i]
            body.set_xy(fp.outline(p))
            m = fp.outline(p, inflated=True, n_arc=8)
            margin.set_data(np.r_[m[:, 0], m[0, 0]], np.r_[m[:, 1], m[0, 1]])
            trail.set_data(xy[: k + 1, i, 0], xy[: k + 1, i, 1])
            label.set_position((p[0], p[1]))
        caption.set_text(f"{title + ' - ' if title else ''}t = {traj.t[k]:.2f} s")
        return []

    try:
        anim = FuncAnimation(fig, draw, frames=frames, blit=False)
        with atomic_output(path) as tmp:
            anim.save(tmp, writer=PillowWriter(fps=fps), dpi=72)
    finally:
        plt.close(fig)
    return path


# -- republishing ------------------------------------------------------------------------------------


def _message_class(msgtype: str):
    """The rclpy message class of ``pkg/msg/Name``, or None if its package is not installed."""
    try:
        pkg, kind, name = msgtype.split("/")
        return getattr(importlib.import_module(f"{pkg}.{kind}"), name)
    except (ValueError, ImportError, AttributeError):
        return None


def _recorded_qos(bag_dir: Path) -> dict:
    """``topic -> TopicQos`` recorded in ``metadata.yaml`` (the live QoS of the run)."""
    from .bag import recorded_topics

    return {t.name: t.qos[0] for t in recorded_topics(bag_dir) if t.qos}


def _republisher_class():
    from rclpy.node import Node

    from .bag import VOLATILE
    from .node.recorder import qos_profile

    class Republisher(Node):
        """Publishes recorded messages at their recorded timing (scaled by ``rate``) with their recorded
        QoS (volatile, depth 10 if none was recorded); ``done`` at the end."""

        TICK_S = 0.005

        def __init__(self, messages, recorded_qos: dict, rate: float, delay_s: float = 0.0, *, context=None):
            super().__init__("furniture_replay", context=context)
            self.skipped: dict[str, str] = {}
            self._pubs = {}
            for m in messages:
                if m.topic in self._pubs or m.topic in self.skipped:
                    continue
                cls = _message_class(m.msgtype)
                if cls is None:
                    self.skipped[m.topic] = m.msgtype
                    self.get_logger().warning(f"not republishing {m.topic}: no Python package for {m.msgtype}")
                    continue
                qos = qos_profile(recorded_qos.get(m.topic, VOLATILE))
                self._pubs[m.topic] = self.create_publisher(cls, m.topic, qos)
            self._messages = [m for m in messages if m.topic in self._pubs]
            self._rate = float(rate)
            self._next = 0
            self._t0_log = self._messages[0].log_time_ns if self._messages else 0
            self._t0_wall: Optional[float] = None
            self._start_s = time.monotonic() + float(delay_s)
            self.published = 0
            self.done = not self._messages
            self.create_timer(self.TICK_S, self._on_tick)

        def _on_tick(self) -> None:
            now = time.monotonic()
            if now < self._start_s:
                return
            if self._t0_wall is None:
                self._t0_wall = now
            elapsed_ns = (now - self._t0_wall) * self._rate * NS_PER_S
            while self._next < len(self._messages):
                m = self._messages[self._next]
                if m.log_time_ns - self._t0_log > elapsed_ns:
                    break
                self._pubs[m.topic].publish(m.cdr)
                self.published += 1
                self._next += 1
            if self._next >= len(self._messages):
                self.done = True

    return Republisher


def republish(bag: Path, rate: float, delay_s: float = 0.0, *, context=None, done=None) -> int:
    """Publish the bag's messages on their topics at the recorded timing; returns the count published.

    ``rate`` scales the speed (2: twice as fast); ``delay_s`` waits before the first message, so that
    subscribers can be discovered (volatile messages sent before a subscriber matched are lost to
    it, as with ``ros2 bag play``). Runs its own executor (a command-line action, not a composable
    node). ``done``: an optional callable that ends the replay early.
    """
    from rclpy.executors import SingleThreadedExecutor

    from furniture_dsm.ros.runtime import StopSignals, spin_until

    messages = bag_messages(bag)
    node = _republisher_class()(messages, _recorded_qos(bag) if Path(bag).is_dir() else {}, rate, delay_s,
                                context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        with StopSignals() as stop:
            spin_until(executor, lambda: node.done or (done is not None and done()), stop)
    finally:
        executor.shutdown()
        count = node.published
        node.destroy_node()
    return count


# -- command line ---------------------------------------------------------------------------------------


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="furniture-replay", description=__doc__.splitlines()[0])
    p.add_argument("bag", help="a rosbag2 directory (or .mcap file) written by sim_node")
    p.add_argument("--png", help="draw the trajectories here (.png)")
    p.add_argument("--gif", help="animate the run here (.gif)")
    p.add_argument("--npz", help="write the trajectory here (.npz, the furniture-simulate format)")
    p.add_argument("--republish", action="store_true",
                   help="publish the bag on its topics (/tf too) at its timing, with the recorded QoS")
    p.add_argument("--rate", type=float, default=1.0, help="republish speed factor, > 0 (default 1)")
    p.add_argument("--delay", type=float, default=0.0, help="seconds to wait before republishing (default 0)")
    return p


def main(argv: Optional[Sequence[str]] = None) -> int:
    args = _parser().parse_args(argv)
    return run_tool(_main, args)


def _main(args) -> int:
    bag = Path(args.bag)
    if not bag.exists():
        raise ConfigError(args.bag, "", "no such bag")
    # every output checked before the bag is read (a bad --gif costs nothing, and leaves no --npz)
    png = check_output_file(args.png, "--png", ".png")
    gif = check_output_file(args.gif, "--gif", ".gif")
    npz = check_output_file(args.npz, "--npz", ".npz")
    if not (args.rate > 0 and math.isfinite(args.rate)):
        raise ConfigError("--rate", "", f"must be > 0, got {args.rate:g}")
    if not (args.delay >= 0 and math.isfinite(args.delay)):
        raise ConfigError("--delay", "", f"must be >= 0, got {args.delay:g}")
    if not (png or gif or npz or args.republish):
        raise ConfigError("furniture-replay", "", "nothing to do: give --png, --gif, --npz or --republish")
    traj, report = load_bag_trajectory(bag) if (png or gif or npz) else (None, None)
    if report is not None and not report.finalized:
        print(f"furniture-replay: {bag}: not finalized (the recorder was killed): recovered {report.message_count} "
              f"messages, {len(traj.t)} complete steps up to t = {traj.t[-1]:.2f} s; {report.truncated_bytes} bytes "
              f"of an unfinished chunk dropped" + (f"; stopped at {report.stop_reason}" if report.stop_reason else ""),
              file=sys.stderr)
    elif report is not None and report.stop_reason:
        print(f"furniture-replay: {bag}: corrupt data: {report.stop_reason}; {report.message_count} messages "
              f"recovered, {len(traj.t)} complete steps up to t = {traj.t[-1]:.2f} s", file=sys.stderr)
    if report is not None and report.skipped_messages:
        print(f"furniture-replay: {bag}: {report.skipped_messages} corrupt messages skipped", file=sys.stderr)
    if npz:
        with writing("--npz", npz):
            traj.save(npz)
        print(f"{npz}: {len(traj.t)} steps, {traj.n_agents} bodies")
    if png:
        from .plotting import plot_trajectory

        with writing("--png", png):
            plot_trajectory(traj, png, title=bag.name)
        print(f"{png}")
    if gif:
        with writing("--gif", gif):
            animate_trajectory(traj, gif, title=bag.name)
        print(f"{gif}")
    if args.republish:
        import rclpy

        from furniture_dsm.ros import runtime as ros_runtime

        ros_runtime.init(None)
        try:
            count = republish(bag, args.rate, args.delay)
        finally:
            rclpy.try_shutdown()
        print(f"republished {count} messages")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
