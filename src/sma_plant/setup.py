"""ament_python package sma_plant: installs like any ROS 2 Jazzy Python package.

Console scripts land in lib/sma_plant (setup.cfg), so that
`ros2 run sma_plant <exe>` finds them; config/ and launch/ are installed under
share/sma_plant.
"""

import os
from glob import glob

from setuptools import find_packages, setup

package_name = "sma_plant"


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
        ("share/" + package_name + "/launch", _files("launch/*")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="SMA workspace maintainers",
    maintainer_email="maintainers@example.org",
    description="SMA actuator model library",
    license="Apache-2.0",
    entry_points={
        # One line per executable, e.g. "plant_node = sma_plant.plant_node:main".
        "console_scripts": [
            "plant_node = sma_plant.plant_node:main",
            "serial_driver_node = sma_plant.serial_driver_node:main",
        ],
    },
)
