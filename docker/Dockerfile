# The stack on a full ROS 2 Jazzy install: colcon builds the three ament_python packages and
# the image runs the demo race. Not buildable on the development machines (no Docker engine).
#   docker build -f docker/Dockerfile -t nnod .   &&   docker run --rm nnod
FROM ros:jazzy
RUN apt-get update && apt-get install -y --no-install-recommends python3-pip python3-venv \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /ws
COPY requirements/ requirements/
# ROS itself comes from the image; the Python dependencies from PyPI, pinned.
RUN grep -vE '^ros-|^ros_' requirements/constraints.txt > /tmp/constraints.txt \
    && grep -vE '^ros-' requirements/requirements.in > /tmp/requirements.txt \
    && pip3 install --break-system-packages -c /tmp/constraints.txt -r /tmp/requirements.txt
COPY src/ src/
RUN mkdir -p ros_ws/src && ln -s /ws/src/race_sim /ws/src/nnod_planner /ws/src/nnod_msgs_py ros_ws/src/ \
    && . /opt/ros/jazzy/setup.sh && cd ros_ws && colcon build --symlink-install
ENV JAX_COMPILATION_CACHE_DIR=/ws/.cache/jax
CMD ["bash", "-c", ". /ws/ros_ws/install/setup.bash && nnod-race --ego neural_nod --rival game --duration 20 --record /ws/bags/demo.mcap"]
