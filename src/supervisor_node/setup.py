from setuptools import find_packages, setup

package_name = "supervisor_node"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="engine-mpc maintainers",
    maintainer_email="maintainers@engine-mpc.dev",
    description="Command supervisor: the one publisher of /engine/command, with a live fallback.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "command_supervisor = supervisor_node.supervisor_node:main",
        ],
    },
)
