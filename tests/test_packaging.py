"""Packaging: the ament_python packages build with colcon and install with pip, the interface
packages build with colcon, and every package.xml declares what its code uses.

Covers src/*/package.xml (and the tf2_msgs stand-in's), setup.py, setup.cfg, the ros2_ws/src
symlinks and scripts/_env.sh. No ROS install is needed: colcon, ament and rosidl come from PyPI
(scripts/requirements.txt).
"""

import ast
import configparser
import importlib.metadata
import os
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

PACKAGES = ("furniture_dsm", "furniture_sim")
INTERFACE_PACKAGES = ("furniture_msgs",)
REPO = Path(__file__).resolve().parents[1]
#: Every package.xml of the repository (the ament_python packages, the interfaces, the stand-in).
MANIFESTS = sorted(REPO.glob("src/**/package.xml"))

# (package, console scripts and their entry points)
CONSOLE_SCRIPTS = {
    "furniture_dsm": {
        "agent_node": "furniture_dsm.ros.agent_node:main",
        "agent_container": "furniture_dsm.ros.agent_container:main",
    },
    "furniture_sim": {
        "sim_node": "furniture_sim.node.sim_node:main",
        "foxglove_live": "furniture_sim.node.foxglove_bridge:main",
        "furniture-simulate": "furniture_sim.cli:main",
        "furniture-eval": "furniture_sim.evaluation.cli:main",
        "furniture-replay": "furniture_sim.replay:main",
        "furniture-field": "furniture_sim.field:main",
    },
}

#: Import names whose rosdep key is not ``python3-<name>``.
ROSDEP_KEY_OF_IMPORT = {"yaml": "python3-yaml", "PIL": "python3-pil", "foxglove": "python3-foxglove-sdk"}


def _ament_packages() -> set:
    """ROS packages: those in the ament index of this environment, and the repository's own."""
    names = {ET.parse(m).getroot().findtext("name") for m in MANIFESTS}
    for prefix in [sys.prefix, *os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)]:
        index = Path(prefix) / "share" / "ament_index" / "resource_index" / "packages"
        if index.is_dir():
            names |= {p.name for p in index.iterdir()}
    return names


def imported_modules(package_dir: Path) -> set:
    """Top-level modules every .py file below ``package_dir`` imports (also inside functions), less
    the standard library, relative imports and the package itself."""
    modules = set()
    for path in package_dir.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                modules |= {alias.name.split(".")[0] for alias in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                modules.add(node.module.split(".")[0])
    return modules - set(sys.stdlib_module_names) - {"__future__", package_dir.name}


def rosdep_keys(modules: set) -> set:
    """The package.xml dependency of each imported module: a ROS package by its name, a Python
    library by its rosdep key (``python3-<name>``)."""
    ros = _ament_packages()
    return {m if m in ros else ROSDEP_KEY_OF_IMPORT.get(m, f"python3-{m}") for m in modules}


def interface_dependencies(package_dir: Path) -> set:
    """Packages whose types the .msg/.srv/.action files of an interface package use (``pkg/Type``)."""
    used = set()
    for path in package_dir.rglob("*"):
        if path.suffix in (".msg", ".srv", ".action"):
            for line in path.read_text().splitlines():
                field = line.split("#", 1)[0].split()
                if field and "/" in field[0]:
                    used.add(field[0].split("/")[0])
    return used - {package_dir.name}


# (package, repository config glob, install destination under share/<package>)
CONFIG_DATA = [
    ("furniture_dsm", "params.yaml", "config"),
    ("furniture_sim", "scenarios/*.yaml", "config/scenarios"),
    ("furniture_sim", "*.rviz", "config"),
    ("furniture_sim", "*.foxglove.json", "config"),
]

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
    assert "rclpy" in {e.text for e in root.findall("exec_depend")}
    assert {e.text for e in root.findall("test_depend")} == {"python3-pytest"}


@pytest.mark.parametrize("package", PACKAGES)
def test_package_xml_declares_exactly_what_the_code_imports(repo_root, package):
    root = ET.parse(repo_root / "src" / package / "package.xml").getroot()
    declared = [e.text for e in root.findall("exec_depend")] + [e.text for e in root.findall("depend")]
    imported = rosdep_keys(imported_modules(repo_root / "src" / package / package))
    assert len(declared) == len(set(declared)), "declared twice"
    assert set(declared) == imported, (f"undeclared: {sorted(imported - set(declared))}; "
                                       f"declared but not imported: {sorted(set(declared) - imported)}")


@pytest.mark.parametrize("manifest", [m for m in MANIFESTS if ET.parse(m).getroot().findtext("export/build_type")
                                      == "ament_cmake"], ids=lambda m: m.parent.name)
def test_interface_package_xml_declares_what_its_messages_use(manifest):
    root = ET.parse(manifest).getroot()
    assert root.get("format") == "3"
    assert {e.text for e in root.findall("buildtool_depend")} == {"ament_cmake", "rosidl_default_generators"}
    assert {e.text for e in root.findall("exec_depend")} == {"rosidl_default_runtime"}
    assert [e.text for e in root.findall("member_of_group")] == ["rosidl_interface_packages"]
    assert {e.text for e in root.findall("depend")} == interface_dependencies(manifest.parent)
    cmake = (manifest.parent / "CMakeLists.txt").read_text()
    listed = set(re.findall(r'"(msg/[A-Za-z0-9_]+\.msg)"', cmake))
    assert listed == {str(p.relative_to(manifest.parent)) for p in manifest.parent.glob("msg/*.msg")}
    assert set(re.search(r"DEPENDENCIES ([\w ]+)", cmake).group(1).split()) == interface_dependencies(manifest.parent)


def test_the_import_reader_sees_lazy_imports_and_maps_keys(tmp_path):
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "a.py").write_text("import os\nimport numpy as np\nfrom . import b\n"
                              "def f():\n    from geometry_msgs.msg import Twist\n    import yaml\n")
    (pkg / "b.py").write_text("from pkg.a import f\nfrom rosbags.typesys import Stores\n")
    assert imported_modules(pkg) == {"numpy", "geometry_msgs", "yaml", "rosbags"}
    assert rosdep_keys(imported_modules(pkg)) == {"python3-numpy", "geometry_msgs", "python3-yaml", "python3-rosbags"}


@pytest.mark.parametrize("package", PACKAGES)
def test_setup_cfg_puts_scripts_where_ros2_run_looks(repo_root, package):
    cfg = configparser.ConfigParser(interpolation=None)
    cfg.read(repo_root / "src" / package / "setup.cfg")
    assert cfg["develop"]["script_dir"] == f"$base/lib/{package}"
    assert cfg["install"]["install_scripts"] == f"$base/lib/{package}"


@pytest.mark.parametrize("package", (*PACKAGES, *INTERFACE_PACKAGES))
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
    """install/ of `colcon build` run on a copy of ros2_ws (symlinks resolved): the Python packages
    and the interface package, with the venv as the underlay (as scripts/build_interfaces.py)."""
    ws = tmp_path_factory.mktemp("ws")
    ignore = shutil.ignore_patterns("__pycache__", "*.egg-info", "build", "install", "log")
    for package in (*PACKAGES, *INTERFACE_PACKAGES):
        shutil.copytree(repo_root / "ros2_ws" / "src" / package, ws / "src" / package,
                        symlinks=False, ignore=ignore)
    env = dict(os.environ, AMENT_PREFIX_PATH=sys.prefix)
    env["COLCON_HOME"] = str(ws / ".colcon")  # no user defaults or mixins
    env.pop("COLCON_DEFAULTS_FILE", None)
    proc = subprocess.run(
        [_venv_tool("colcon"), "build", "--base-paths", "src",
         "--event-handlers", "console_direct-", "console_stderr-",
         "--cmake-args", f"-DPython3_EXECUTABLE={sys.executable}", "-DBUILD_TESTING=OFF"],
        cwd=ws, env=env, stdin=subprocess.DEVNULL, capture_output=True, text=True,
        timeout=COLCON_TIMEOUT_S,
    )
    assert proc.returncode == 0, f"colcon build failed:\n{proc.stdout}\n{proc.stderr}"
    return ws / "install"


@pytest.mark.long
@pytest.mark.parametrize("package", PACKAGES)
def test_colcon_installs_console_scripts_for_ros2_run(colcon_install, package):
    lib = colcon_install / package / "lib" / package
    for script in CONSOLE_SCRIPTS[package]:
        assert (lib / script).is_file(), f"missing {lib / script}"
        assert os.access(lib / script, os.X_OK)


@pytest.mark.long
@pytest.mark.parametrize("package", PACKAGES)
def test_colcon_installs_ament_index_marker_and_manifest(colcon_install, package):
    share = colcon_install / package / "share"
    assert (share / "ament_index" / "resource_index" / "packages" / package).is_file()
    assert (share / package / "package.xml").is_file()
    site_packages = list((colcon_install / package / "lib").glob("python3*/site-packages"))
    assert len(site_packages) == 1
    assert (site_packages[0] / package / "__init__.py").is_file()


@pytest.mark.long
@pytest.mark.parametrize(("package", "pattern", "dest"), CONFIG_DATA)
def test_colcon_installs_repo_config(repo_root, colcon_install, package, pattern, dest):
    sources = sorted((repo_root / "config").glob(pattern))
    if not sources:
        pytest.skip(f"no config/{pattern} in the repository yet")
    installed = colcon_install / package / "share" / package / dest
    for source in sources:
        assert (installed / source.name).read_bytes() == source.read_bytes()


@pytest.mark.long
def test_colcon_builds_the_interface_package_with_its_type_hash(colcon_install):
    """The installed AgentDescription imports from the install alone (setup.sh) and has the hash rosbags computes."""
    share = colcon_install / "furniture_msgs" / "share" / "furniture_msgs"
    assert (share / "msg" / "AgentDescription.msg").is_file()
    script = ("import rclpy, sys\n"
              "from furniture_msgs.msg import AgentDescription\n"
              "from furniture_sim.bag.types import type_hash\n"
              "rclpy.init()\n"
              "node = rclpy.create_node('hash_probe')\n"
              "node.create_publisher(AgentDescription, '/probe/description', 1)\n"
              "(info,) = node.get_publishers_info_by_topic('/probe/description')\n"
              "print(info.topic_type_hash, type_hash('furniture_msgs/msg/AgentDescription'))\n"
              "import furniture_msgs; print(furniture_msgs.__file__)\n")
    env = {k: v for k, v in os.environ.items() if k not in ("AMENT_PREFIX_PATH", "_ROS_WHEELS_BOOTSTRAP_COMPLETE")}
    proc = subprocess.run(["bash", "-c", f". '{colcon_install}/setup.sh' && '{sys.executable}' -c \"$0\"", script],
                          env=env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    live, computed, module = proc.stdout.split()
    assert live == computed and re.fullmatch(r"RIHS01_[0-9a-f]{64}", live)
    assert module.startswith(str(colcon_install))


def test_the_tf2_msgs_stand_in_is_built_only_where_no_tf2_msgs_is_importable(tmp_path):
    import importlib.util

    spec = importlib.util.spec_from_file_location("build_interfaces", REPO / "scripts" / "build_interfaces.py")
    build_interfaces = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(build_interfaces)
    venv = Path(sys.prefix)
    assert build_interfaces.STAND_IN_MARK in (venv / "share" / "tf2_msgs" / "package.xml").read_text()
    assert build_interfaces.tf2_msgs_needed(venv)  # ours: rebuilt with the other interfaces
    # another prefix without our stand-in, where tf2_msgs imports (here: ours, as an upstream one would): not built
    assert not build_interfaces.tf2_msgs_needed(tmp_path)


@pytest.mark.long
def test_scenario_names_resolve_in_an_installed_share(colcon_install, tmp_path):
    """Without the repository's config/ (FURNITURE_DSM_CONFIG_DIR elsewhere), `ward` is the installed one."""
    env = dict(os.environ, FURNITURE_DSM_CONFIG_DIR=str(tmp_path),
               AMENT_PREFIX_PATH=f"{colcon_install / 'furniture_sim'}{os.pathsep}{sys.prefix}")
    script = "from furniture_dsm.scenario import resolve_scenario; print(resolve_scenario('ward'))"
    proc = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert Path(proc.stdout.strip()) == (colcon_install / "furniture_sim" / "share" / "furniture_sim" / "config"
                                         / "scenarios" / "ward.yaml")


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


def test_one_version_everywhere():
    """Issue 24: ``__version__`` said 0.2.0 (and provenance recorded it) while setup.py and package.xml
    said 0.1.0. Every package's setup.py, package.xml and ``__version__`` now agree."""
    import furniture_dsm
    import furniture_sim

    want = furniture_dsm.__version__
    assert furniture_sim.__version__ == want
    for pkg in ("furniture_dsm", "furniture_sim", "furniture_msgs"):
        xml = ET.parse(REPO / "src" / pkg / "package.xml").getroot()
        assert xml.findtext("version") == want, pkg
    for pkg in PACKAGES:
        assert re.search(rf'version="{re.escape(want)}"', (REPO / "src" / pkg / "setup.py").read_text()), pkg
