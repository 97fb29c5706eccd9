"""ament_python package furniture_sim; builds with colcon and with pip.

``config`` in this folder is a relative symlink to the repository's ``config/``
(colcon requires relative ``data_files``, and a symlink keeps them inside the
package wherever the folder is reached from, e.g. ``ros2_ws/src``).
``config/scenarios/*.yaml`` are installed to
``share/furniture_sim/config/scenarios``, the RViz config and the Foxglove layout
(``config/*.rviz``, ``config/*.foxglove.json``) to ``share/furniture_sim/config``.
"""

import glob
import os

from setuptools import find_packages, setup

PACKAGE_NAME = "furniture_sim"
HERE = os.path.dirname(os.path.abspath(__file__))

data_files = [
    ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE_NAME]),
    ("share/" + PACKAGE_NAME, ["package.xml"]),
]
scenario_files = sorted(glob.glob("config/scenarios/*.yaml", root_dir=HERE))
if scenario_files:
    data_files.append(("share/" + PACKAGE_NAME + "/config/scenarios", scenario_files))
view_files = sorted(glob.glob("config/*.rviz", root_dir=HERE) + glob.glob("config/*.foxglove.json", root_dir=HERE))
if view_files:  # the RViz config and the Foxglove layout (docs/ros.md)
    data_files.append(("share/" + PACKAGE_NAME + "/config", view_files))

setup(
    name=PACKAGE_NAME,
    version="0.2.0",
    packages=find_packages(exclude=["test", "tests"]),
    data_files=data_files,
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="furniture_dsm team",
    maintainer_email="furniture_dsm@example.com",
    description="Simulator, evaluation, recording and replay tools for furniture_dsm.",
    license="Apache-2.0",
    python_requires=">=3.10",
    entry_points={
        "console_scripts": [
            "sim_node = furniture_sim.node.sim_node:main",
            "foxglove_live = furniture_sim.node.foxglove_bridge:main",
            "furniture-simulate = furniture_sim.cli:main",
            "furniture-eval = furniture_sim.evaluation.cli:main",
            "furniture-replay = furniture_sim.replay:main",
            "furniture-field = furniture_sim.field:main",
        ],
    },
)
