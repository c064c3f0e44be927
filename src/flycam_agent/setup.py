"""ament_python package setup for flycam_agent."""

from setuptools import find_packages, setup

package_name = "flycam_agent"

setup(
    name=package_name,
    version="0.2.0",
    packages=find_packages(exclude=["test"]),
    package_data={package_name: ["scenarios/*.yaml", "py.typed"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="flycam maintainers",
    maintainer_email="maintainers@flycam.dev",
    description="The flying camera agent of flycam.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "agent = flycam_agent.node:main",
        ],
    },
)
