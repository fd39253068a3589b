from setuptools import find_packages, setup

package_name = "engine_common"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={"engine_common": ["csrc/*.h", "fastdds.xml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools", "numpy", "PyYAML", "mcap", "mcap-ros2-support", "tqdm"],
    zip_safe=True,
    maintainer="engine-mpc maintainers",
    maintainer_email="maintainers@engine-mpc.dev",
    description="The ground layer: topic names, QoS, units, limits, message helpers, the lockstep protocol, node scaffolding, metrics, bags and the graph tools.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "bag_recorder = engine_common.recorder:main",
            "bag_replayer = engine_common.replayer:main",
        ],
        "engine-mpc.commands": [
            "launch = engine_common.launch:main",
            "topic = engine_common.introspect:topic_main",
            "node = engine_common.introspect:node_main",
            "param = engine_common.introspect:param_main",
            "bag = engine_common.bag.cli:main",
        ],
    },
)
