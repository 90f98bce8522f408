"""Subpackage discovery for the package-dir mapping in pyproject.toml.

A static list would silently drop a new subfolder from the wheel while an editable install
still imports it, so every package under the three mapped folders is found here.
"""

from setuptools import find_namespace_packages, setup

ROOTS = {
    "manigraph": "rust/python/manigraph",
    "manigraph.envs": "envs",
    "manigraph.policies": "policies",
    "manigraph.configs": "configs",
}

packages = []
for name, folder in ROOTS.items():
    packages.append(name)
    # Namespace packages too: the folders of data files (``data/graphs``, ``configs/rl``) are
    # packages to setuptools, which warns of every one left out.
    subs = find_namespace_packages(folder, exclude=["__pycache__", "*.__pycache__"])
    packages += [f"{name}.{sub}" for sub in subs]

# One abi3 wheel for every CPython >= 3.10 (pyo3's abi3-py310 feature builds for it).
setup(packages=packages, options={"bdist_wheel": {"py_limited_api": "cp310"}})
