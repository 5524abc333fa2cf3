"""Packaging beyond pyproject.toml's metadata: the top-level ``configs/`` ship in the wheel.

``configs/`` stays the one source of the service config, missions, worlds and vehicles (the
repository's documented place); setuptools installs it as the package ``geoavoid_mav.configs``
(:mod:`geoavoid_mav.resources` finds it there, or in a checkout next to the package).
"""

from setuptools import find_packages, setup

CONFIG_PACKAGES = ["geoavoid_mav.configs"]

setup(
    packages=find_packages(include=["geoavoid_mav*", "sitl*"]) + CONFIG_PACKAGES,
    package_dir={"geoavoid_mav.configs": "configs"},
    package_data={"geoavoid_mav.configs": ["*.yaml", "*/*.yaml"]},
)
