from setuptools import setup

PACKAGE = "cf_common"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=[PACKAGE],
    package_data={PACKAGE: ["fastdds_client.xml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    description="Shared ROS helpers: parameters from specs, QoS, message conversions",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [],
    },
)
