"""ament_python build of precision_stage_ros.

install_requires stays ROS-clean, as in any ROS package: rclpy and the message
packages come from a ROS distro (or, on machines without one, from the
``ros-jazzy-*`` wheels listed in requirements/ros-wheels.txt). The pip-only
dependencies are extras, as ranges for installing into an environment of one's own;
the exact versions this repository is tested with are requirements/*.lock.
"""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "precision_stage_ros"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    package_data={PACKAGE: ["data/*.yaml", "data/*.xml"]},
    license_files=["LICENSE"],
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
        (f"share/{PACKAGE}/config/foxglove", glob("config/foxglove/*.json")),
        (f"share/{PACKAGE}/launch", glob("launch/*.py")),
    ],
    install_requires=["setuptools"],
    extras_require={
        # What a ROS distro does not ship for this package.
        "core": ["numpy>=1.24", "PyYAML>=6"],
        # The reader and writer import zstandard and lz4 for the chunk codecs.
        "mcap": ["mcap>=1.1", "mcap-ros2-support>=0.5", "zstandard>=0.21", "lz4>=4"],
        "plot": ["matplotlib>=3.6"],
        "frf": ["control>=0.10", "scipy>=1.10"],
        "batch": ["numba>=0.59"],
        "cluster": ["dask[distributed]>=2024.1"],
        "parquet": ["pyarrow>=14"],
        # The logger's live view (viewer: true) for the Foxglove app.
        "viewer": ["foxglove-sdk>=0.30"],
        "test": [
            "pytest>=7",
            "pytest-timeout>=2.3",
            "pytest-xdist>=3.5",
            "hypothesis>=6",
            "rosbags>=0.10",
            "mypy>=1.5",
            "websockets>=12",
        ],
    },
    zip_safe=True,
    maintainer="precision_stage_ros maintainers",
    maintainer_email="maintainers@precision-stage.dev",
    description="Lock-step ROS 2 adaptive control of a high-precision motion stage.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "precision-stage = precision_stage_ros.app.cli:main",
            "stage_node = precision_stage_ros.ros.stage_node:main",
            "controller_node = precision_stage_ros.ros.controller_node:main",
            "logger_node = precision_stage_ros.ros.logger_node:main",
        ],
    },
)
