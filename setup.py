"""ament_python package vgd_ros (see README.md)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "vgd_ros"
NODES = ("camera_ingest", "occupancy_fusion", "decomposition", "loose_limbed_model")

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=[PACKAGE, f"{PACKAGE}.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="vgd_ros developers",
    maintainer_email="vgd-ros@example.org",
    description="Volume Geometric Decomposition of multi-view captures as a ROS 2 node graph",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "vgd = vgd_ros.cli.main:main",
            *(f"{node} = vgd_ros.nodes.{node}:main" for node in NODES),
        ],
    },
)
