from setuptools import find_packages, setup

package_name = "engine_lstm"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={package_name: ["models/*/*.json", "models/*/*.npz", "csrc/*.c", "csrc/*.h"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="engine-mpc maintainers",
    maintainer_email="maintainers@engine-mpc.dev",
    description="The two-level LSTM engine model: architecture, torch/numpy/CasADi forms, "
                "artifact, training and evaluation.",
    license="Apache-2.0",
    entry_points={
        "engine-mpc.commands": [
            "train-model = engine_lstm.train:main",
            "eval-model = engine_lstm.evaluate:main",
        ],
    },
)
