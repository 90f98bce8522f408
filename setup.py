"""Subpackage discovery for the package-dir mapping in pyproject.toml.

A static list would silently drop a new subfolder from the wheel while an editable install
still imports it, so every package under the three mapped folders is found here.
"""

from setuptools import find_packages, setup

ROOTS = {
    "manigraph": "rust/python/manigraph",
    "manigraph.envs": "envs",
    "manigraph.policies": "policies",
    "manigraph.configs": "configs",
}

packages = []
for name, folder in ROOTS.items():
    packages.append(name)
    packages += [f"{name}.{sub}" for sub in find_packages(folder)]

# One abi3 wheel for every CPython >= 3.10 (pyo3's abi3-py310 feature builds for it).
setup(packages=packages, options={"bdist_wheel": {"py_limited_api": "cp310"}})
