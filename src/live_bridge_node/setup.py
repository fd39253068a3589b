from setuptools import find_packages, setup

package_name = "live_bridge_node"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools", "foxglove-sdk", "websockets"],
    zip_safe=False,
    maintainer="engine-mpc maintainers",
    maintainer_email="maintainers@engine-mpc.dev",
    description="Live view: every topic of the graph served to Foxglove over WebSocket.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "live_bridge = live_bridge_node.bridge_node:main",
        ],
    },
)
