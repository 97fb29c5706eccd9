"""What the simulator node reports and records: throttled warnings, the misuse it counted (commands
ignored, outside descriptions, bad input), ``/diagnostics``, the one-line summary, the statistics file
(:meth:`SimReports.timing`) and each message's way into the bag (:meth:`SimReports._record`).

A concern of :class:`~furniture_sim.node.sim_node.SimNode`, split out of it by concept (a mixin: it
reads the state the node sets up).
"""

from __future__ import annotations

import time
from typing import Optional

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray

from furniture_dsm.errors import ConfigError, bounded
from furniture_dsm.ros import convert as rc
from furniture_dsm.ros.diagnostics import diagnostic_array
from furniture_dsm.ros.identity import gid_text

__all__ = ["SimReports", "WARNING_PERIOD_S"]

#: At most one warning per kind of bad input or misuse per this period (s).
WARNING_PERIOD_S = 5.0


class SimReports:
    """The simulator's reports and recording (a mixin of :class:`~furniture_sim.node.sim_node.SimNode`;
    see the module docstring)."""

    def _warn(self, key: str, text: str) -> None:
        """A throttled warning (one per ``key`` per WARNING_PERIOD_S), its text bounded."""
        held = self._throttle(key, time.monotonic())
        if held is not None:
            self.get_logger().warning(bounded(text) + (f" ({held} more like it in the last {WARNING_PERIOD_S:g} s)"
                                                       if held else ""))

    @staticmethod
    def _count(table: dict, topic: str, gid: bytes) -> None:
        per = table.setdefault(topic, {})
        per[gid] = per.get(gid, 0) + 1

    def _node_of(self, topic: str, gid: bytes) -> str:
        """The node of a publisher (remembered once the graph knows it), else ``publisher <GID>``."""
        if gid not in self._names:
            node = self.graph.node_of(topic, gid)
            if node is None:
                return f"publisher {gid_text(gid)}"
            self._names[gid] = node
        return self._names[gid]

    def _named(self, table: dict) -> dict[str, dict[str, int]]:
        out: dict[str, dict[str, int]] = {}
        for topic, per in table.items():
            named = out.setdefault(topic, {})
            for gid, count in per.items():
                who = self._node_of(topic, gid)
                named[who] = named.get(who, 0) + count
        return out

    @property
    def ignored_commands(self) -> dict[str, dict[str, int]]:
        """Commands ignored (neither the agent nor an allowed operator): ``topic -> {node: count}``."""
        return self._named(self._ignored)

    @property
    def outside_descriptions(self) -> dict[str, dict[str, int]]:
        """Descriptions of a running agent from another publisher: ``topic -> {node: count}``."""
        return self._named(self._outside)

    def _reject(self, key: str, text: str) -> None:
        self.rejected[key] = self.rejected.get(key, 0) + 1
        self._warn(key, text)

    def _record(self, topic: str, data: bytes, stamp_ns: Optional[int] = None) -> None:
        """Record ``topic`` (its name in this ward) at ``stamp_ns`` (default: the current state's stamp), under
        its name in the default namespace (:meth:`~furniture_dsm.ros.names.WardNames.recorded`)."""
        if self.recorder is not None and not self._closed:  # under its name in the default namespace
            self.recorder.record(self.names.recorded(topic), data, self.run.stamp_ns if stamp_ns is None else stamp_ns)

    @property
    def publishers_max(self) -> dict:
        """Largest publisher count seen per policed topic."""
        return self.graph.publishers_max

    @property
    def foreign_publishers(self) -> dict:
        """``topic -> node names`` that published on a topic they do not own."""
        return self.graph.foreign_publishers

    def _on_diagnostics(self, data: bytes) -> None:
        self._record(self.names.diagnostics, data, 0 if self.started_s is None else None)
        if self.done is not None and not self._drained:  # the agents' count of their commands
            try:
                statuses = rc.decode(data, "diagnostics", DiagnosticArray, self.names.diagnostics).status
            except ConfigError:
                return
            for status in statuses:
                values = {kv.key: kv.value for kv in status.values}
                if status.hardware_id in self.run.stats and values.get("run", "").startswith("ended"):
                    try:
                        self._run_commands[status.hardware_id] = int(values.get("run_commands", ""))
                    except ValueError:
                        continue

    def _publish_diagnostics(self) -> None:
        """/diagnostics: the simulator's health over the last period (:mod:`.health`)."""
        st = self.run.stats.values()
        interventions = {k: sum(getattr(s, k) for s in st) for k in ("clipped_speed", "non_finite",
                                                                       "clipped_acceleration")}
        status = self.health.report(time.monotonic(), step_index=self.run.step_index,
                                    started=self.started_s is not None and not self.holding(), done=self.done,
                                    waiting_for=self._waiting_for(),
                                    interventions=interventions, foreign_publishers=self.graph.foreign_publishers,
                                    ignored_commands=self.ignored_commands,
                                    outside_descriptions=self.outside_descriptions, ghosts=sorted(self.ghosts),
                                    rejected=sum(self.rejected.values()))
        self._diagnostics_pub.publish(diagnostic_array([status], self.get_clock().now().nanoseconds))
        self.published["diagnostics"] += 1

    def _waiting_for(self) -> list[str]:
        """What the run waits for before it steps: agents not up, or (the start hold) not answered yet."""
        if self.started_s is None:
            return self.not_ready()
        if self.holding():
            return [f"{n} (no answer to state 0 yet)" for n in self.run.waiting_for()]
        return []

    def wall_s(self) -> float:
        """Wall time since the start (s; 0 before it), up to the end once ended."""
        if self.started_s is None:
            return 0.0
        return (self.ended_s or time.monotonic()) - self.started_s

    def summary(self) -> str:
        """One line: why the run ended, steps, simulated and wall time, converged agents, misuse seen."""
        conv = self.run.converged_names()
        st = self.run.stats.values()
        return (f"ended_by={self.done or 'running'} steps={self.run.step_index} "
                f"sim_time={self.run.sim.t:.2f} s wall={self.wall_s():.2f} s "
                f"converged={len(conv)}/{len(self.run.controlled)} "
                f"clipped_speed={sum(s.clipped_speed for s in st)} "
                f"clipped_acceleration={sum(s.clipped_acceleration for s in st)} "
                f"non_finite={sum(s.non_finite for s in st)} rejected={sum(self.rejected.values())} "
                f"foreign_publishers={self.graph.foreign_count()} "
                f"ignored_commands={sum(sum(v.values()) for v in self.ignored_commands.values())} "
                f"outside_descriptions={sum(sum(v.values()) for v in self.outside_descriptions.values())} "
                f"ghosts={','.join(sorted(self.ghosts)) or 'none'}")

    def timing(self) -> dict:
        """Reply latency and deadline statistics per agent, and the realtime tick jitter (JSON-ready)."""
        ticks = np.diff(np.asarray(self._tick_times)) if len(self._tick_times) > 1 else np.zeros(0)
        dt = self.config.scenario.dt
        return {
            "mode": self.config.mode,
            "namespace": self.names.namespace,
            "dt_s": dt,
            "steps": self.run.step_index,
            "ended_by": self.done,
            "wall_s": self.wall_s(),
            # realtime: of wall_s, how long the clock was held at state 0 for the agents' first answers
            "start_hold_s": self.start_hold_s,
            "tick_period_ms_mean": float(ticks.mean() * 1e3) if ticks.size else None,
            "tick_period_ms_max": float(ticks.max() * 1e3) if ticks.size else None,
            # the first period holds the start (the first states, the bag's first writes: 0.3-0.5 s here),
            # so the steady run's longest period is given apart
            "tick_period_ms_max_after_first": float(ticks[1:].max() * 1e3) if ticks.size > 1 else None,
            # where the longest period ended: wall s after the first tick, and how many ticks in
            "tick_period_max_at_s": float(self._tick_times[int(ticks.argmax()) + 1] - self._tick_times[0])
            if ticks.size else None,
            "tick_period_max_at_tick": int(ticks.argmax()) + 1 if ticks.size else None,
            "late_ticks": int(np.sum(ticks > 1.5 * dt)) if ticks.size else 0,
            "limits": dict(self.config.limits.__dict__),
            "agents": {n: st.summary() for n, st in self.run.stats.items()},
            "rejected": dict(self.rejected),
            "publishers_max": dict(self.graph.publishers_max),
            "foreign_publishers": {t: sorted(v) for t, v in self.graph.foreign_publishers.items()},
            "ignored_commands": {t: dict(v) for t, v in self.ignored_commands.items()},
            "outside_descriptions": {t: dict(v) for t, v in self.outside_descriptions.items()},
            "ghosts": {n: dict(g) for n, g in self.ghosts.items()},
            "allow_teleop": list(self.config.allow_teleop),
            "published": dict(self.published),
            "recorded": self.recorder.message_counts() if self.recorder is not None else {},
        }
