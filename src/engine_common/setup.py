from setuptools import find_packages, setup

package_name = "engine_common"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={"engine_common": ["csrc/*.h", "fastdds.xml", "fastdds_localhost.xml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools", "numpy", "PyYAML", "mcap", "mcap-ros2-support", "tqdm"],
    zip_safe=True,
    maintainer="engine-mpc maintainers",
    maintainer_email="maintainers@engine-mpc.dev",
    description="The ground layer: topic names, QoS, units, limits, message helpers, the lockstep protocol, node scaffolding, the graph builder and runner, metrics and the bag format.",
    license="Apache-2.0",
)
