#!/usr/bin/env bash
# Run the test suite in the project's venv (created or refreshed by _env.sh).
# Arguments go to pytest, e.g. `bash scripts/test.sh tests/test_packaging.py -k colcon`.
# The default run leaves out the tests marked `long` (whole-run fault and load tests, 15-35 s each);
# `bash scripts/test.sh --all` (what .ci/run calls) runs every test.
# Hypothesis draws its examples from a fixed seed (tests/conftest.py, profile "ci"), so a fresh clone
# runs what the last one ran; HYPOTHESIS_PROFILE=explore draws new ones.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
# shellcheck source=scripts/_env.sh
source scripts/_env.sh
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST  # (also set by _env.sh) discovery never leaves this host
# Lint before the tests (scripts/ruff.toml: pycodestyle and pyflakes, lines up to 120 characters);
# any finding stops the run here with ruff's output and its non-zero status.
if [ -x "$VIRTUAL_ENV/bin/ruff" ]; then
    "$VIRTUAL_ENV/bin/ruff" check --quiet --config scripts/ruff.toml src tests scripts
else
    echo "test.sh: ruff is not installed in $VIRTUAL_ENV (scripts/requirements.txt); skipping the lint" >&2
fi
# No top-level pytest.ini is allowed, so the config lives in tests/ and the
# rootdir is pinned to the repo root (testpaths = tests, .pytest_cache here).
tier=(-m "not long")
if [ "${1:-}" = "--all" ]; then
    shift
    tier=()
fi
exec python -m pytest -c tests/pytest.ini --rootdir . -q -rs "${tier[@]}" "$@"
