from glob import glob

from setuptools import find_packages, setup

package_name = "lpv_mpc_node"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={package_name: ["models/*/*.json"]},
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
    description="LPV-MPC: LPV-ARX engine model, its identification, and the LPV-MPC node.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "lpv_mpc_node = lpv_mpc_node.lpv_mpc_node:main",
        ],
        "engine-mpc.controllers": [
            "lpv = lpv_mpc_node.spec:LPV",
        ],
        "engine-mpc.bench": [
            "lpv = lpv_mpc_node.bench:main",
        ],
        "engine-mpc.commands": [
            "identify-lpv = lpv_mpc_node.identify:main",
            "eval-lpv = lpv_mpc_node.identify:eval_main",
        ],
    },
)
