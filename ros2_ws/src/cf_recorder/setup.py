from setuptools import setup

PACKAGE = "cf_recorder"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=[PACKAGE],
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    description="Recorder node: online metrics, episode summary and rosbag2 MCAP bag",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "recorder_node = cf_recorder.recorder_node:main",
            "scene_server = cf_recorder.scene_server:main",
        ],
    },
)
