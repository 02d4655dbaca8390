"""ament_python package sma_plant: installs like any ROS 2 Jazzy Python package.

Console scripts land in lib/<package_name> (setup.cfg), so that ``ros2 run <package_name>
<exe>`` finds them; every file under config/ and launch/ is installed under
share/<package_name> with its sub-directories. The three setup.py of the workspace have
this one shape: only package_name, DESCRIPTION and the console_scripts differ.
"""

import os

from setuptools import find_packages, setup

package_name = "sma_plant"
DESCRIPTION = "SMA actuator model, simulated plant node, board protocol and serial driver"


def _data_files(*tops):
    """(share/<pkg>/<dir>, [files]) for every directory below ``tops`` that holds plain
    files, sorted (caches and editor backups excluded)."""
    out = []
    for top in tops:
        for d, subdirs, files in sorted(os.walk(top)):
            subdirs[:] = sorted(s for s in subdirs if s != "__pycache__")
            keep = sorted(os.path.join(d, f) for f in files if not f.endswith("~"))
            if keep:
                out.append((os.path.join("share", package_name, d), keep))
    return out


setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        *_data_files("config", "launch"),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="SMA workspace maintainers",
    maintainer_email="maintainers@example.org",
    description=DESCRIPTION,
    license="Apache-2.0",
    entry_points={
        # One line per executable: "<exe> = <module>:<function>".
        "console_scripts": [
            "plant_node = sma_plant.nodes.plant_node:main",
            "serial_driver_node = sma_plant.board.driver_node:main",
        ],
    },
)
