from glob import glob

from setuptools import find_packages, setup

package_name = "engine_mpc"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/launch", glob("launch/*.launch.yaml")),
        ("share/" + package_name + "/config", glob("config/*.yaml")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="engine-mpc maintainers",
    maintainer_email="maintainers@engine-mpc.dev",
    description="The engine-mpc application: umbrella CLI, main job, comparison, pipeline, "
                "launch and config files.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "engine-mpc = engine_mpc.cli:main",
        ],
        "engine-mpc.commands": [
            "run = engine_mpc.runner:main",
            "compare = engine_mpc.compare:main",
            "reproduce = engine_mpc.reproduce:main",
            "bench = engine_mpc.bench:main",
            "replay = engine_mpc.replay:main",
            "faults = engine_mpc.faults:main",
        ],
        "engine-mpc.bench": [
            "sweep = engine_mpc.sweep:main",
            "pareto = engine_mpc.pareto:main",
            "graph = engine_mpc.bench_graph:main",
        ],
    },
)
