# colcon reads this file when run from ros2_ws/ (colcon-defaults' workspace file): `make setup`,
# the Dockerfile (through `make setup`) and a user's own `cd ros2_ws && colcon build` all
# build the same overlay. One merged prefix, ros2_ws/install, like .venv and /opt/ros/jazzy:
# executables at install/lib/<package>/<executable>. No --symlink-install: with setuptools
# >= 80 (requirements.txt pins 84.2.1) ament_python's symlinked develop install breaks.
build:
  merge-install: true
  cmake-args:
    - -DBUILD_TESTING=OFF
    - -DCMAKE_BUILD_TYPE=Release
