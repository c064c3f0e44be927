"""ament_python package setup for flycam_tools."""

from setuptools import find_packages, setup

package_name = "flycam_tools"

setup(
    name=package_name,
    version="0.2.0",
    packages=find_packages(exclude=["test"]),
    package_data={package_name: ["sweeps/*.yaml", "py.typed"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="flycam maintainers",
    maintainer_email="maintainers@flycam.dev",
    description="flycam analysis and batch tools.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "flycam-sim = flycam_tools.entry:sim",
            "flycam-scenario = flycam_tools.cli:main",
            "flycam-recorder = flycam_tools.recorder:main",
            "flycam-judge = flycam_tools.entry:judge",
            "flycam-replay = flycam_tools.replay:main",
            "flycam-director = flycam_tools.entry:director",
            "flycam-live-judge = flycam_tools.live_judge:main",
            "flycam-live-view = flycam_tools.live_view:main",
            "flycam-sweep = flycam_tools.sweep:main",
            "flycam-figures = flycam_tools.figures:main",
        ],
    },
)
