"""Subpackage discovery for the package-dir mapping in pyproject.toml.

A static list would silently drop a new subfolder from the wheel while an editable install
still imports it, so every package under the three mapped folders is found here.
"""

from setuptools import find_packages, setup

ROOTS = {
    "manigraph": "rust/python/manigraph",
    "manigraph.envs": "envs",
    "manigraph.policies": "policies",
}

packages = []
for name, folder in ROOTS.items():
    packages.append(name)
    packages += [f"{name}.{sub}" for sub in find_packages(folder)]

setup(packages=packages)
