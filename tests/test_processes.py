"""furniture_sim.processes: what /proc says of a process, and how agents are grouped."""

import os
import threading
from pathlib import Path

from furniture_sim.processes import RunProcesses, agent_groups, cpu_seconds, rss_mib, thread_cpu


def test_agent_groups_cover_every_agent_in_order():
    names = [f"bed{i}" for i in range(1, 12)]
    groups = agent_groups(names, 5)
    assert groups == [names[0:5], names[5:10], names[10:]]
    assert agent_groups(names, 1) == [[n] for n in names]
    assert agent_groups(names, 0) == [[n] for n in names]
    assert [RunProcesses.label(g) for g in groups] == ["bed1..bed5", "bed6..bed10", "bed11"]


def test_proc_readings_of_this_process():
    busy = threading.Thread(target=lambda: sum(i * i for i in range(2_000_000)), name="busy_one")
    busy.start()
    busy.join()
    assert cpu_seconds(os.getpid()) > 0.0
    assert 1.0 < rss_mib(os.getpid()) < 100_000
    threads = thread_cpu(os.getpid())
    # by thread name: this process's main thread is named as the process (/proc/self/comm)
    assert sum(threads.values()) > 0.0 and (Path("/proc/self/comm").read_text().strip() in threads), threads
    assert cpu_seconds(2 ** 22 + 12345) is None and rss_mib(2 ** 22 + 12345) is None
