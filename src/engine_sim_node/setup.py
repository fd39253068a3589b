from glob import glob

from setuptools import find_packages, setup

package_name = "engine_sim_node"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={package_name: ["profiles/*.csv", "csrc/*.c"]},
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
    description="Engine simulation model, plant node, reference node and data generation.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "engine_sim_node = engine_sim_node.plant_node:main",
            "reference_node = engine_sim_node.reference_node:main",
            "fixed_command_node = engine_sim_node.fixed_command_node:main",
        ],
        "engine-mpc.controllers": [
            "fixed = engine_sim_node.spec:FIXED",
        ],
        "engine-mpc.commands": [
            "esm-map = engine_sim_node.esm_map:main",
            "datagen = engine_sim_node.datagen:main",
            "demo = engine_sim_node.demo:main",
        ],
    },
)
