from setuptools import find_packages, setup

package_name = "engine_common"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="engine-mpc maintainers",
    maintainer_email="maintainers@engine-mpc.dev",
    description="Shared topic names, QoS, message helpers, lockstep protocol and the engine-mpc CLI.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "engine-mpc = engine_common.cli:main",
            "bag_recorder = engine_common.recorder:main",
        ],
    },
)
