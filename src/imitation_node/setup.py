from glob import glob

from setuptools import find_packages, setup

package_name = "imitation_node"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={package_name: ["models/*/*.json", "models/*/*.npz", "csrc/*.c"]},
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
    description="Imitative LSTM-NMPC: NMPC data collection, policy training, imitation node.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "imitation_node = imitation_node.imitation_node:main",
            "imitation_speed_node = imitation_node.imitation_node:main_speed",
        ],
        "engine-mpc.controllers": [
            "imitation = imitation_node.spec:IMITATION",
            "imitation_speed = imitation_node.spec:IMITATION_SPEED",
        ],
        "engine-mpc.bench": [
            "imitation = imitation_node.bench:main",
        ],
        "engine-mpc.commands": [
            "collect-imitation = imitation_node.collect:main",
            "train-imitation = imitation_node.train:main",
            "eval-imitation = imitation_node.evaluate:main",
        ],
    },
)
