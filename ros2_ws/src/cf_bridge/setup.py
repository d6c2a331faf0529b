from setuptools import setup

PACKAGE = "cf_bridge"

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
    description="SUMO bridge node: owns the libsumo World, publishes states and snapshots, "
    "applies commands",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "bridge_node = cf_bridge.bridge_node:main",
        ],
    },
)
