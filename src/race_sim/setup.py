"""race_sim: pip-installable and an ament_python package (colcon build works from ros_ws/)."""
from setuptools import find_packages, setup

PKG = "race_sim"
setup(
    name=PKG,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    # The real tracks ship as package data (licences and sources in race_sim/tracks/README.md).
    package_data={PKG: ["data/*.csv", "config/*.yaml", "tracks/README.md",
                        "tracks/*/*.csv", "tracks/*/LICENSE"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PKG}"]),
        (f"share/{PKG}", ["package.xml"]),
    ],
    install_requires=["jax", "numpy", "pyyaml"],
    python_requires=">=3.10",
    entry_points={"console_scripts": [
        "nnod-sim = race_sim.sim_node:main",
    ]},
)
