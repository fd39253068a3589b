from glob import glob

from setuptools import find_packages, setup

package_name = "benchmark_ecu_node"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={package_name: ["maps/*.yaml"]},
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
    description="Benchmark ECU: calibration maps on the ESM and the map-based ECU node.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "benchmark_ecu_node = benchmark_ecu_node.ecu_node:main",
        ],
        "engine-mpc.controllers": [
            "ecu = benchmark_ecu_node.spec:ECU",
        ],
        "engine-mpc.commands": [
            "calibrate-ecu = benchmark_ecu_node.calibrate:main",
        ],
    },
)
