from setuptools import find_packages, setup

package_name = "ros_tools"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools", "PyYAML"],
    zip_safe=True,
    maintainer="engine-mpc maintainers",
    maintainer_email="maintainers@engine-mpc.dev",
    description="The project's own ros2 launch, ros2cli (topic, node, param) and rosbag2 tools "
                "(record, play, info, reindex; the bag_recorder and bag_replayer nodes), for a "
                "machine with the ROS 2 wheels and without those tools.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "bag_recorder = ros_tools.recorder:main",
            "bag_replayer = ros_tools.replayer:main",
        ],
        "engine-mpc.commands": [
            "launch = ros_tools.launch:main",
            "topic = ros_tools.introspect:topic_main",
            "node = ros_tools.introspect:node_main",
            "param = ros_tools.introspect:param_main",
            "bag = ros_tools.bag_cli:main",
        ],
    },
)
