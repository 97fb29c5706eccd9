"""Packaging: the two ament_python packages build with colcon and install with pip.

Covers src/*/package.xml, setup.py, setup.cfg, the ros2_ws/src symlinks and
scripts/_env.sh. No ROS install is needed: colcon and ament_package come from
PyPI (scripts/requirements.txt).
"""

import configparser
import importlib.metadata
import os
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

PACKAGES = ("furniture_dsm", "furniture_sim")

# (package, console scripts and their entry points)
CONSOLE_SCRIPTS = {
    "furniture_dsm": {
        "agent_node": "furniture_dsm.ros.agent_node:main",
    },
    "furniture_sim": {
        "sim_node": "furniture_sim.sim_node:main",
        "furniture-simulate": "furniture_sim.cli:main",
        "furniture-eval": "furniture_sim.evaluation.cli:main",
        "furniture-replay": "furniture_sim.replay:main",
    },
}

EXEC_DEPENDS = {
    "furniture_dsm": {
        "rclpy", "std_msgs", "geometry_msgs", "nav_msgs",
        "python3-numpy", "python3-scipy", "python3-yaml",
    },
    "furniture_sim": {
        "rclpy", "std_msgs", "geometry_msgs", "nav_msgs", "visualization_msgs",
        "rosgraph_msgs", "furniture_dsm",
        "python3-numpy", "python3-scipy", "python3-yaml", "python3-matplotlib",
    },
}

# (package, repository config glob, install destination under share/<package>)
CONFIG_DATA = {
    "furniture_dsm": ("params.yaml", "config"),
    "furniture_sim": ("scenarios/*.yaml", "config/scenarios"),
}

VENV_BIN = Path(sys.executable).parent
COLCON_TIMEOUT_S = 240


def _venv_tool(name):
    path = shutil.which(name, path=str(VENV_BIN)) or shutil.which(name)
    assert path, f"{name} not found next to {sys.executable} nor on PATH (scripts/requirements.txt)"
    return path


# --- package.xml / setup.cfg -------------------------------------------------


@pytest.mark.parametrize("package", PACKAGES)
def test_package_xml_is_format_3_ament_python(repo_root, package):
    root = ET.parse(repo_root / "src" / package / "package.xml").getroot()
    assert root.tag == "package"
    assert root.get("format") == "3"
    assert root.findtext("name") == package
    assert root.findtext("license") == "Apache-2.0"
    assert root.findtext("maintainer") == "furniture_dsm team"
    assert root.findtext("export/build_type") == "ament_python"
    exec_depends = {e.text for e in root.findall("exec_depend")}
    assert "rclpy" in exec_depends
    assert exec_depends == EXEC_DEPENDS[package]
    assert {e.text for e in root.findall("test_depend")} == {"python3-pytest"}


@pytest.mark.parametrize("package", PACKAGES)
def test_setup_cfg_puts_scripts_where_ros2_run_looks(repo_root, package):
    cfg = configparser.ConfigParser(interpolation=None)
    cfg.read(repo_root / "src" / package / "setup.cfg")
    assert cfg["develop"]["script_dir"] == f"$base/lib/{package}"
    assert cfg["install"]["install_scripts"] == f"$base/lib/{package}"


@pytest.mark.parametrize("package", PACKAGES)
def test_ros2_ws_links_are_relative_and_resolve(repo_root, package):
    link = repo_root / "ros2_ws" / "src" / package
    assert link.is_symlink()
    assert os.readlink(link) == f"../../src/{package}"
    assert link.resolve() == (repo_root / "src" / package).resolve()


# --- pip (editable, in the venv) ---------------------------------------------


@pytest.mark.parametrize(
    ("package", "script", "target"),
    [(p, s, t) for p, scripts in CONSOLE_SCRIPTS.items() for s, t in scripts.items()],
)
def test_console_script_in_venv(package, script, target):
    assert shutil.which(script, path=str(VENV_BIN)), f"{script} not in {VENV_BIN}"
    dist = importlib.metadata.distribution(package)
    entry_points = {ep.name: ep.value for ep in dist.entry_points if ep.group == "console_scripts"}
    assert entry_points.get(script) == target


# --- colcon --------------------------------------------------------------------


@pytest.fixture(scope="module")
def colcon_install(repo_root, tmp_path_factory):
    """install/ of `colcon build` run on a copy of ros2_ws (symlinks resolved)."""
    ws = tmp_path_factory.mktemp("ws")
    ignore = shutil.ignore_patterns("__pycache__", "*.egg-info", "build", "install", "log")
    for package in PACKAGES:
        shutil.copytree(repo_root / "ros2_ws" / "src" / package, ws / "src" / package,
                        symlinks=False, ignore=ignore)
    env = dict(os.environ)
    env["COLCON_HOME"] = str(ws / ".colcon")  # no user defaults or mixins
    env.pop("COLCON_DEFAULTS_FILE", None)
    proc = subprocess.run(
        [_venv_tool("colcon"), "build", "--base-paths", "src",
         "--event-handlers", "console_direct-", "console_stderr-"],
        cwd=ws, env=env, stdin=subprocess.DEVNULL, capture_output=True, text=True,
        timeout=COLCON_TIMEOUT_S,
    )
    assert proc.returncode == 0, f"colcon build failed:\n{proc.stdout}\n{proc.stderr}"
    return ws / "install"


@pytest.mark.parametrize("package", PACKAGES)
def test_colcon_installs_console_scripts_for_ros2_run(colcon_install, package):
    lib = colcon_install / package / "lib" / package
    for script in CONSOLE_SCRIPTS[package]:
        assert (lib / script).is_file(), f"missing {lib / script}"
        assert os.access(lib / script, os.X_OK)


@pytest.mark.parametrize("package", PACKAGES)
def test_colcon_installs_ament_index_marker_and_manifest(colcon_install, package):
    share = colcon_install / package / "share"
    assert (share / "ament_index" / "resource_index" / "packages" / package).is_file()
    assert (share / package / "package.xml").is_file()
    site_packages = list((colcon_install / package / "lib").glob("python3*/site-packages"))
    assert len(site_packages) == 1
    assert (site_packages[0] / package / "__init__.py").is_file()


@pytest.mark.parametrize("package", PACKAGES)
def test_colcon_installs_repo_config(repo_root, colcon_install, package):
    pattern, dest = CONFIG_DATA[package]
    sources = sorted((repo_root / "config").glob(pattern))
    if not sources:
        pytest.skip(f"no config/{pattern} in the repository yet")
    installed = colcon_install / package / "share" / package / dest
    for source in sources:
        assert (installed / source.name).read_bytes() == source.read_bytes()


# --- scripts/_env.sh -----------------------------------------------------------


def _source_env(repo_root, cwd, env_overrides):
    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
    env.update(env_overrides)
    script = (
        "set -euo pipefail; "
        f"source '{repo_root}/scripts/_env.sh'; "
        'printf "%s\\n" "$ROS_AUTOMATIC_DISCOVERY_RANGE" "$RMW_IMPLEMENTATION" '
        '"$ROS_DOMAIN_ID" "$(command -v python)"'
    )
    return subprocess.run(["bash", "-c", script], cwd=cwd, env=env, stdin=subprocess.DEVNULL,
                          capture_output=True, text=True, timeout=60)


def _venv_is_current(repo_root):
    return Path(sys.prefix).resolve() == (repo_root / ".venv").resolve() and (
        repo_root / ".venv" / ".furniture_env_stamp"
    ).is_file()


@pytest.mark.parametrize(
    ("env_overrides", "expected_domain"),
    [({}, None), ({"ROS_DOMAIN_ID": "42"}, "42"), ({"ROS_DOMAIN_ID": ""}, None)],
)
def test_env_sh_is_silent_when_current(repo_root, tmp_path, env_overrides, expected_domain):
    if not _venv_is_current(repo_root):
        pytest.skip("not running in the repo's .venv (use scripts/test.sh); would reinstall it")
    proc = _source_env(repo_root, tmp_path, env_overrides)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    discovery, rmw, domain, python = proc.stdout.splitlines()
    assert discovery == "LOCALHOST"
    assert rmw == "rmw_fastrtps_cpp"
    if expected_domain is None:
        assert 1 <= int(domain) <= 100
    else:
        assert domain == expected_domain
    assert Path(python).parent == repo_root / ".venv" / "bin"
