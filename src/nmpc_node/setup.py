from glob import glob

from setuptools import find_packages, setup

package_name = "nmpc_node"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={package_name: ["csrc/*.c"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        # the controller's part of the closed-loop graph (closed_loop.launch.yaml includes it)
        ("share/" + package_name + "/launch", glob("launch/*.launch.yaml")),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="engine-mpc maintainers",
    maintainer_email="maintainers@engine-mpc.dev",
    description="The LSTM state estimator and the LSTM-NMPC.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "state_estimator_node = nmpc_node.estimator_node:main",
            "nmpc_node = nmpc_node.nmpc_node:main",
            "nmpc_speed_node = nmpc_node.nmpc_node:main_speed",
        ],
        "engine-mpc.controllers": [
            "nmpc = nmpc_node.spec:NMPC",
            "nmpc_speed = nmpc_node.spec:NMPC_SPEED",
        ],
        "engine-mpc.bench": [
            "nmpc = nmpc_node.bench:main",
        ],
    },
)
