"""Shared fixtures: repository paths and per-test ROS 2 domain isolation.

ROS 2 traffic of the test suite stays on this host: ROS_AUTOMATIC_DISCOVERY_RANGE
is set to LOCALHOST in ``os.environ`` when this module is imported, before any
test can call ``rclpy.init()``.
"""

import itertools
import os
from pathlib import Path

import pytest
from hypothesis import settings

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

# Property tests draw their examples from a fixed seed by default ("ci"): a fresh clone runs the
# examples the last one ran, so a landing never depends on the draw. HYPOTHESIS_PROFILE=explore
# draws new examples on every run (how the two fresh-clone failures of issue 21 were found and then
# searched for again: 5 seeds over every property test, 60 over the rotation symmetry).
# No deadline in either: hypothesis's per-example deadline (200 ms) is a wall-clock assertion, and the
# first example of a test pays for loading the compiled kernels on a loaded machine.
settings.register_profile("ci", derandomize=True, database=None, deadline=None)
settings.register_profile("explore", derandomize=False, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

REPO_ROOT = Path(__file__).resolve().parents[1]

# ROS_DOMAIN_ID range handed out by ``ros_domain``: 1..101 (0, the default
# domain, is never used, so tests do not meet stray nodes on it; run_scenario.sh
# takes its own from 102..230).
_DOMAIN_MIN = 1
_DOMAIN_COUNT = 101
_domain_counter = itertools.count()
#: Lock files of the domains in use, shared by every pytest process on this machine.
DOMAIN_LOCK_DIR = Path(os.environ.get("TMPDIR", "/tmp")) / "furniture_dsm_test_domains"
#: A domain released less than this long ago is not handed out again while another is free: the
#: DDS participants of a process killed on it (a fault test) linger for their lease duration.
DOMAIN_QUIET_S = 30.0


def next_domain_id(pid=None):
    """Return the next ROS_DOMAIN_ID for this process, in 1..101.

    Successive calls in one process give distinct ids for the first 101 calls;
    the pid shifts the sequence so that concurrent pytest processes most likely
    start on different ids (:func:`lock_domain` makes sure they never share one).
    """
    pid = os.getpid() if pid is None else pid
    offset = (pid * 37) % _DOMAIN_COUNT
    return _DOMAIN_MIN + (offset + next(_domain_counter)) % _DOMAIN_COUNT


def lock_domain():
    """``(domain_id, lock_file)``: a domain that no other test on this machine holds.

    Candidates come from :func:`next_domain_id`; each is held by an exclusive ``flock`` on
    ``DOMAIN_LOCK_DIR/<id>.lock`` until the file is closed. Domains released within
    ``DOMAIN_QUIET_S`` are skipped on a first pass.
    """
    import fcntl
    import time

    DOMAIN_LOCK_DIR.mkdir(parents=True, exist_ok=True)
    first = next_domain_id() - _DOMAIN_MIN
    candidates = [_DOMAIN_MIN + (first + k) % _DOMAIN_COUNT for k in range(_DOMAIN_COUNT)]
    for quiet in (True, False):
        for domain_id in candidates:
            path = DOMAIN_LOCK_DIR / f"{domain_id}.lock"
            f = open(path, "a+")
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                f.close()
                continue
            if quiet and time.time() - path.stat().st_mtime < DOMAIN_QUIET_S and path.stat().st_size:
                f.close()
                continue
            return domain_id, f
    raise RuntimeError(f"no free ROS_DOMAIN_ID in {_DOMAIN_MIN}..{_DOMAIN_MIN + _DOMAIN_COUNT - 1} "
                       f"(locks in {DOMAIN_LOCK_DIR})")


def release_domain(lock_file) -> None:
    """Mark the domain recently used (its mtime and content) and release its lock."""
    lock_file.seek(0)
    lock_file.truncate()
    lock_file.write(f"{os.getpid()}\n")
    lock_file.flush()
    lock_file.close()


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

    No other test on this machine (in this or a concurrent pytest process) holds the same id
    while this one runs (:func:`lock_domain`).

    Also sets ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST. Both are restored after
    the test. rclpy reads them in ``rclpy.init()``, so request this fixture
    before initialising (or pass ``domain_id=`` to ``rclpy.init`` explicitly).
    Subprocesses started by the test inherit them.
    """
    domain_id, lock = lock_domain()
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain_id))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    try:
        yield domain_id
    finally:
        release_domain(lock)


@pytest.fixture
def ros(ros_domain):
    """A :class:`ros_helpers.RosHarness` on this test's own domain (test modules may define their own)."""
    from ros_helpers import RosHarness

    with RosHarness(ros_domain) as harness:
        yield harness


@pytest.fixture
def three_beds(repo_root):
    """config/scenarios/three_beds.yaml."""
    return repo_root / "config/scenarios/three_beds.yaml"
