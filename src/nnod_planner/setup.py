"""nnod_planner: pip-installable and an ament_python package (colcon build works from ros_ws/)."""
from setuptools import find_packages, setup

PKG = "nnod_planner"
setup(
    name=PKG,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={PKG: ["config/*.yaml", "models/*/*", "models/noisy/*/*"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PKG}"]),
        (f"share/{PKG}", ["package.xml"]),
    ],
    install_requires=["jax", "numpy", "race_sim"],
    python_requires=">=3.10",
    entry_points={"console_scripts": [
        "nnod-headless-race = nnod_planner.headless:main",
        "nnod-planner = nnod_planner.planner_node:main",
        "nnod-race = nnod_planner.launch:main",
        "nnod-eval = nnod_planner.evaluation.eval:main",
        "nnod-endurance = nnod_planner.evaluation.endurance:main",
        "nnod-lap = nnod_planner.evaluation.lap:main",
        "nnod-indecision = nnod_planner.evaluation.indecision:main",
        "nnod-collect = nnod_planner.learning.data.collect:main",
        "nnod-train = nnod_planner.learning.train:main",
    ]},
)
