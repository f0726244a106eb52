"""ament_python build of glassloc_sim: scenes, renderer, camera emulator, Fetch bridge, benchmarks."""

from glob import glob

from setuptools import find_packages, setup

package_name = "glassloc_sim"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={"": ["*.urdf", "*.yaml", "*.json", "*.obj", "*.png"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{package_name}"]),
        (f"share/{package_name}", ["package.xml"]),
        (f"share/{package_name}/config/scenes", glob("../config/scenes/*.yaml") + glob("../config/scenes/*.json")),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="GlassLoc ROS developers",
    maintainer_email="glassloc@example.com",
    description="Simulation for GlassLoc ROS: plenoptic renderer, Lytro emulator, pybullet Fetch bridge.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "fetch_bridge = glassloc_sim.nodes.fetch_bridge:main",
            "lytro_emulator = glassloc_sim.lytro_emulator.server:main",
            "glassloc-render = glassloc_sim.render.cli:main",
            "glassloc-bench = glassloc_sim.bench:main",
        ],
    },
)
