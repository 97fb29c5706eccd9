"""Build the project's ROS 2 interface packages into the venv (called by scripts/_env.sh).

    python scripts/build_interfaces.py VENV

- Rewrites the include directories that the rosidl wheels' ``share/*/cmake/*rosidl_generator_pyExport*.cmake``
  name (those of the machine the wheels were built on) to this interpreter's Python and numpy
  include directories; needed after every install of those wheels, harmless when done.
- Builds ``src/furniture_msgs`` and, where no ``tf2_msgs`` is importable (there is no tf2_msgs
  wheel), the same-named stand-in ``src/stand_in/tf2_msgs`` with colcon, merged into the venv: the
  venv is the ament prefix (``share/ament_index``), its ``lib/`` is on the library path of every
  venv Python (the ros wheels' bootstrapper) and the Python packages land in its site-packages.

Exit status 0, or 1 with the tail of the build log.
"""

from __future__ import annotations

import os
import subprocess
import sys
import sysconfig
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
INTERFACES = [REPO / "src" / "furniture_msgs"]
TF2_MSGS_STAND_IN = REPO / "src" / "stand_in" / "tf2_msgs"
#: Words in the stand-in's package.xml description that tell it from an upstream tf2_msgs.
STAND_IN_MARK = "furniture_dsm stand-in"
#: Include directories the wheels were built with.
BUILD_BOX_PYTHON_INCLUDE = "/opt/python/cp311-cp311/include/python3.11"
BUILD_BOX_NUMPY_INCLUDE = "/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include"
LOG_TAIL_LINES = 40
BUILD_TIMEOUT_S = 600


def rewrite_include_dirs(venv: Path) -> int:
    """Point the wheels' generator_py export files at this interpreter's includes; files changed."""
    import numpy

    python_include = sysconfig.get_paths()["include"]
    changed = 0
    for path in sorted(venv.glob("share/*/cmake/*rosidl_generator_pyExport*.cmake")):
        text = path.read_text()
        new = text.replace(BUILD_BOX_PYTHON_INCLUDE, python_include).replace(BUILD_BOX_NUMPY_INCLUDE,
                                                                             numpy.get_include())
        if new != text:
            path.write_text(new)
            changed += 1
    return changed


def tf2_msgs_needed(venv: Path) -> bool:
    """No tf2_msgs is importable, or the one importable is our stand-in (rebuilt with the others)."""
    manifest = venv / "share" / "tf2_msgs" / "package.xml"
    if manifest.is_file() and STAND_IN_MARK in manifest.read_text():
        return True
    probe = subprocess.run([sys.executable, "-c", "import tf2_msgs.msg"], capture_output=True)
    return probe.returncode != 0


def build(venv: Path, packages: list[Path]) -> int:
    build_base = venv / "build" / "interfaces"
    build_base.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, AMENT_PREFIX_PATH=str(venv), COLCON_HOME=str(build_base / "colcon_home"))
    env.pop("COLCON_DEFAULTS_FILE", None)
    cmd = [str(venv / "bin" / "colcon"), "--log-base", str(build_base / "log"), "build",
           "--base-paths", *map(str, packages), "--build-base", str(build_base), "--install-base", str(venv),
           "--merge-install", "--event-handlers", "console_direct-", "console_stderr-", "status-",
           "--cmake-args", f"-DPython3_EXECUTABLE={sys.executable}", "-DBUILD_TESTING=OFF"]
    log = build_base / "build.log"
    with log.open("w") as out:
        proc = subprocess.run(cmd, env=env, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                              timeout=BUILD_TIMEOUT_S)
    if proc.returncode != 0:
        tail = log.read_text(errors="replace").splitlines()[-LOG_TAIL_LINES:]
        print("build_interfaces: colcon build failed:\n" + "\n".join(tail), file=sys.stderr)
    return proc.returncode


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print("usage: python scripts/build_interfaces.py VENV", file=sys.stderr)
        return 2
    venv = Path(argv[0]).resolve()
    rewrite_include_dirs(venv)
    packages = list(INTERFACES)
    if tf2_msgs_needed(venv):
        packages.append(TF2_MSGS_STAND_IN)
    return 0 if build(venv, packages) == 0 else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
