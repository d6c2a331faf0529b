# A real ROS 2 Jazzy image of the workspace: `ros2 run`, `ros2 launch`, `ros2 param set` and
# `ros2 bag record/info` work on the cf_* nodes here.
#
#   docker build -t cf-stack .
#   docker run --rm -it cf-stack ros2 launch cf_bringup graph.launch.py scenario:=platoon \
#       num_controlled:=10 model:=bcm
#   docker run --rm cf-stack make test
#
# The build is CI's own `make setup` (the same colcon build of ros2_ws into ros2_ws/install,
# flags in ros2_ws/colcon_defaults.yaml), with the system's ROS 2 as the underlay instead of
# the ros-jazzy-* wheels: .venv sees the system's packages, and gets the rest of
# requirements.txt (torch, libsumo, rosbags, colcon, pytest, hypothesis, ...) from PyPI.
FROM ros:jazzy-ros-base

ENV DEBIAN_FRONTEND=noninteractive \
    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST

RUN apt-get update && apt-get install -y --no-install-recommends \
        cmake g++ make python3-venv python3-pip python3-numpy \
        ros-jazzy-rosbag2-storage-mcap ros-jazzy-launch-ros \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /opt/cf_stack
COPY . .
# requirements.txt without what the system's ROS 2 brings (the ros-jazzy-* wheels, catkin-pkg)
# and numpy: the system's rclpy and message modules are built against its numpy 1.x, which
# numpy 2 cannot load (for a smaller CPU-only image, point pip at PyTorch's CPU index for torch)
RUN grep -vE '^(ros-jazzy-|catkin-pkg|numpy)' requirements.txt > /tmp/requirements-image.txt \
    && . /opt/ros/jazzy/setup.sh \
    && make setup PYTHON=/usr/bin/python3 VENV_ARGS=--system-site-packages \
        REQUIREMENTS=/tmp/requirements-image.txt UNDERLAY=/opt/ros/jazzy \
    && rm -rf /root/.cache/pip \
    && echo "source /opt/cf_stack/ros2_ws/install/setup.bash" >> /root/.bashrc

SHELL ["/bin/bash", "-c"]
# the overlay's setup.bash sources its underlays (/opt/ros/jazzy, then .venv) first
ENTRYPOINT ["/bin/bash", "-c", "source /opt/cf_stack/ros2_ws/install/setup.bash && exec \"$@\"", "--"]
CMD ["bash"]
