"""ament_python package setup for flycam_px4."""

from setuptools import find_packages, setup

package_name = "flycam_px4"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={package_name: ["py.typed"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="flycam maintainers",
    maintainer_email="maintainers@flycam.dev",
    description="PX4 bridge of flycam: one bridge node per vehicle, and the SITL scene node.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "flycam-px4-bridge = flycam_px4.cli:bridge",
            "flycam-px4-scene = flycam_px4.cli:scene",
        ],
    },
)
