"""ament_python package sma_controller: installs like any ROS 2 Jazzy Python package.

Console scripts land in lib/sma_controller (setup.cfg), so that
`ros2 run sma_controller <exe>` finds them; config/ and launch/ are installed under
share/sma_controller.
"""

import os
from glob import glob

from setuptools import find_packages, setup

package_name = "sma_controller"


def _files(pattern):
    """Plain files matching pattern, sorted (sub-directories and editor backups excluded)."""
    return sorted(p for p in glob(pattern) if os.path.isfile(p) and not p.endswith("~"))


setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", _files("config/*")),
        ("share/" + package_name + "/config/scenarios", _files("config/scenarios/*")),
        ("share/" + package_name + "/launch", _files("launch/*")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="SMA workspace maintainers",
    maintainer_email="maintainers@example.org",
    description="Control-zone selector",
    license="Apache-2.0",
    entry_points={
        # One line per executable, e.g. "controller_node = sma_controller.controller_node:main".
        "console_scripts": [
            "reference_node = sma_controller.reference_node:main",
            "zone_selector_node = sma_controller.zone_selector_node:main",
            "controller_node = sma_controller.controller_node:main",
            "recorder_node = sma_controller.recorder:main",
            "open_loop_node = sma_controller.open_loop_node:main",
            "bringup = sma_controller.bringup:main",
            "composed_graph = sma_controller.composed_graph:main",
        ],
    },
)
