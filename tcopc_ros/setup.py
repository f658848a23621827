"""ament_python package definition of tcopc_ros (also installable with pip)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "tcopc_ros"

#: Console scripts: ROS 2 nodes (``ros2 run tcopc_ros <name>``) and CLIs.
CONSOLE_SCRIPTS = [
    "tcopc_sim = tcopc_ros.cli.sim:main",
    "tcopc_analyze = tcopc_ros.cli.analyze:main",
    "tcopc_monitor = tcopc_ros.ros.monitor:main",
    "tcopc_study = tcopc_ros.cli.study:main",
    "hub_node = tcopc_ros.ros.hub_node:main",
    "remote_node = tcopc_ros.ros.remote_node:main",
    "delay_relay = tcopc_ros.ros.delay_relay:main",
    "recorder = tcopc_ros.ros.recorder:main",
    "std_bridge = tcopc_ros.ros.std_bridge:main",
]

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={PACKAGE: ["scenarios/*.yaml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/scenarios", glob(f"{PACKAGE}/scenarios/*.yaml")),
        (f"share/{PACKAGE}/config", glob("config/*.yaml") + glob("config/*.xml")),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="tcopc_ros maintainers",
    maintainer_email="maintainers@tcopc-ros.invalid",
    description="Tunable Centralized Optimal Passivity Control for multiport networked systems",
    license="Apache-2.0",
    python_requires=">=3.10",
    entry_points={"console_scripts": CONSOLE_SCRIPTS},
)
