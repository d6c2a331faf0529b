# A real ROS 2 Jazzy image of the workspace: `ros2 run`, `ros2 launch`, `ros2 param set` and
# `ros2 bag record/info` work on the cf_* nodes here.
#
#   docker build -t cf-stack .
#   docker run --rm -it cf-stack ros2 launch cf_bringup graph.launch.py scenario:=platoon \
#       num_controlled:=10 model:=bcm
FROM ros:jazzy-ros-base

ENV DEBIAN_FRONTEND=noninteractive \
    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST \
    PIP_BREAK_SYSTEM_PACKAGES=1

RUN apt-get update && apt-get install -y --no-install-recommends \
        python3-pip python3-colcon-common-extensions python3-yaml python3-numpy \
        python3-matplotlib python3-tqdm \
        ros-jazzy-rosbag2-storage-mcap ros-jazzy-launch-ros \
    && rm -rf /var/lib/apt/lists/*

# Simulation, learning and bag tooling from PyPI (for a smaller CPU-only image, point pip at
# PyTorch's CPU wheel index for torch)
RUN pip3 install --no-cache-dir libsumo==1.28.0 eclipse-sumo==1.28.0 rosbags==0.11.9 \
        torch==2.13.0

WORKDIR /opt/cf_stack
COPY . .
# the pure packages (sumo_bridge, policies) for the nodes to import
RUN pip3 install --no-cache-dir --no-deps --no-build-isolation -e .
# cf_msgs (ros2_ws/src/cf_msgs links msgs_schema) and the node packages
RUN . /opt/ros/jazzy/setup.sh && cd ros2_ws && colcon build --symlink-install \
    && echo "source /opt/cf_stack/ros2_ws/install/setup.bash" >> /root/.bashrc

SHELL ["/bin/bash", "-c"]
ENTRYPOINT ["/bin/bash", "-c", "source /opt/ros/jazzy/setup.bash && source /opt/cf_stack/ros2_ws/install/setup.bash && exec \"$@\"", "--"]
CMD ["bash"]
