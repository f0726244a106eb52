"""ament_python build of glassloc_ros: the ROS-free GlassLoc core and its rclpy nodes."""

from glob import glob

from setuptools import find_packages, setup

package_name = "glassloc_ros"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={"": ["*.urdf", "*.yaml", "*.json", "*.pt", "*.md"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{package_name}"]),
        (f"share/{package_name}", ["package.xml"]),
        (f"share/{package_name}/config", glob("../config/*.yaml")),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="GlassLoc ROS developers",
    maintainer_email="glassloc@example.com",
    description="GlassLoc grasp detection for transparent objects from multi-view light fields.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "lightfield_player = glassloc_ros.nodes.lightfield_player:main",
            "lytro_driver = glassloc_ros.nodes.lytro_driver:main",
            "dlv_builder = glassloc_ros.nodes.dlv_builder:main",
            "grasp_detector = glassloc_ros.nodes.grasp_detector:main",
            "arm_executor = glassloc_ros.nodes.arm_executor:main",
            "bag_record = glassloc_ros.nodes.bag_record:main",
            "bag_play = glassloc_ros.nodes.bag_play:main",
            "glassloc_launch = glassloc_ros.launcher:launch_main",
            "glassloc_commander = glassloc_ros.commander:main",
        ],
    },
)
