from setuptools import setup

PACKAGE = "cf_controller"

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
    description="Controller node: one vehicle's car-following model, swappable at runtime",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "controller_node = cf_controller.controller_node:main",
            "controller_container = cf_controller.controller_container:main",
        ],
    },
)
