"""Package layout: the repository's top-level folders install as subpackages of ``uagrasp``.

The folders robot/, gpisp/, taskspace/, experiments/ and urdf/ sit beside uagrasp/ in the
repository (the layout the project asked for), but install as ``uagrasp.robot``,
``uagrasp.gpisp``, ... so that no generic top-level name lands in a user's site-packages.
Every package below each folder is discovered automatically, so none can be forgotten; a folder
of data only (experiments/profiles/) is listed as a namespace package, as Python sees it, so that
setuptools ships its files without warning that it was left out.
Everything else (metadata, dependencies, entry points) is in pyproject.toml.
"""

from setuptools import find_namespace_packages, setup

# repository folder -> import name under uagrasp
SUBPACKAGES = {
    "robot": "uagrasp.robot",
    "gpisp": "uagrasp.gpisp",
    "taskspace": "uagrasp.taskspace",
    "experiments": "uagrasp.experiments",
    "urdf": "uagrasp.urdf",
}

package_dir = {"uagrasp": "uagrasp"}


def _below(folder: str) -> list[str]:
    return find_namespace_packages(folder, exclude=["*__pycache__*"])


packages = ["uagrasp", *(f"uagrasp.{p}" for p in _below("uagrasp"))]
for folder, name in SUBPACKAGES.items():
    package_dir[name] = folder
    packages.append(name)
    packages.extend(f"{name}.{p}" for p in _below(folder))

setup(packages=packages, package_dir=package_dir)
