"""Shared fixtures: repository paths and per-test ROS 2 domain isolation.

ROS 2 traffic of the test suite stays on this host: ROS_AUTOMATIC_DISCOVERY_RANGE
is set to LOCALHOST in ``os.environ`` when this module is imported, before any
test can call ``rclpy.init()``.
"""

import itertools
import os
from pathlib import Path

import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

REPO_ROOT = Path(__file__).resolve().parents[1]

# ROS_DOMAIN_ID range handed out by ``ros_domain``: 1..101 (0, the default
# domain, is never used, so tests do not meet stray nodes on it).
_DOMAIN_MIN = 1
_DOMAIN_COUNT = 101
_domain_counter = itertools.count()


def next_domain_id(pid=None):
    """Return the next ROS_DOMAIN_ID for this process, in 1..101.

    Successive calls in one process give distinct ids for the first 101 calls;
    the pid shifts the sequence so that concurrent pytest processes (e.g.
    xdist workers) most likely start on different ids.
    """
    pid = os.getpid() if pid is None else pid
    offset = (pid * 37) % _DOMAIN_COUNT
    return _DOMAIN_MIN + (offset + next(_domain_counter)) % _DOMAIN_COUNT


def pytest_report_header(config):
    return (
        f"ROS_AUTOMATIC_DISCOVERY_RANGE={os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE']} "
        f"RMW_IMPLEMENTATION={os.environ.get('RMW_IMPLEMENTATION', '<unset>')} "
        f"ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '<unset>')}"
    )


@pytest.fixture(scope="session")
def repo_root():
    """Repository root (Path, absolute, symlinks resolved)."""
    return REPO_ROOT


@pytest.fixture
def ros_domain(monkeypatch):
    """A ROS_DOMAIN_ID (int, 1..101) of this test's own, exported in os.environ.

    Also sets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST. Both are restored after
    the test. rclpy reads them in ``rclpy.init()``, so request this fixture
    before initialising (or pass ``domain_id=`` to ``rclpy.init`` explicitly).
    Subprocesses started by the test inherit them.
    """
    domain_id = next_domain_id()
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain_id))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    yield domain_id
