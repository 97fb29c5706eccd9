"""ament_python package furniture_dsm; builds with colcon and with pip.

``config`` in this folder is a relative symlink to the repository's ``config/``
(colcon requires relative ``data_files``, and a symlink keeps them inside the
package wherever the folder is reached from, e.g. ``ros2_ws/src``).
``config/params.yaml`` is installed to ``share/furniture_dsm/config`` when it
exists.
"""

import glob
import os

from setuptools import find_packages, setup

PACKAGE_NAME = "furniture_dsm"
HERE = os.path.dirname(os.path.abspath(__file__))

data_files = [
    ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE_NAME]),
    ("share/" + PACKAGE_NAME, ["package.xml"]),
]
params_files = sorted(glob.glob("config/params.yaml", root_dir=HERE))
if params_files:
    data_files.append(("share/" + PACKAGE_NAME + "/config", params_files))

setup(
    name=PACKAGE_NAME,
    version="0.2.0",
    packages=find_packages(exclude=["test", "tests"]),
    data_files=data_files,
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="furniture_dsm team",
    maintainer_email="furniture_dsm@example.com",
    description="Decentralized collision avoidance for mobile furniture by dynamical-system modulation.",
    license="Apache-2.0",
    python_requires=">=3.10",
    entry_points={
        "console_scripts": [
            "agent_node = furniture_dsm.ros.agent_node:main",
            "agent_container = furniture_dsm.ros.agent_container:main",
            "ward_relay = furniture_dsm.ros.ward_relay:main",
            "agent_preload = furniture_dsm.ros.preload:main",
            "agent_spawn = furniture_dsm.ros.spawn:main",
        ],
    },
)
