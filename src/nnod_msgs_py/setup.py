"""nnod_msgs_py: pip-installable and an ament_python package (colcon build works from ros_ws/)."""
from setuptools import find_packages, setup

PKG = "nnod_msgs_py"
setup(
    name=PKG,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PKG}"]),
        (f"share/{PKG}", ["package.xml"]),
    ],
    install_requires=["numpy"],
    entry_points={"console_scripts": [
        "nnod-record = nnod_msgs_py.record_node:main",
        "nnod-replay = nnod_msgs_py.replay_node:main",
        "nnod-viz = nnod_msgs_py.viz_node:main",
        "nnod-bag2rerun = nnod_msgs_py.bag2rerun:main",
        "nnod-bag = nnod_msgs_py.bag_tool:main",
    ]},
    python_requires=">=3.10",
)
