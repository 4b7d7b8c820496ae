"""ament_python build of usv_formation_msgs_py (also installable with pip for the console scripts)."""
from setuptools import find_packages, setup

package_name = "usv_formation_msgs_py"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "tests"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="usv-formation maintainers",
    maintainer_email="maintainers@usv-formation.invalid",
    description="Topic names, QoS profiles and message conversions for usv-formation.",
    license="Apache-2.0",
    python_requires=">=3.10",
    entry_points={
        "console_scripts": [
        ],
    },
)
