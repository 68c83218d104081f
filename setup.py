"""ament_python package; also installs with pip (dependencies pinned in requirements.txt)."""

from glob import glob
from xml.etree import ElementTree

from setuptools import find_packages, setup

PACKAGE = "terrain_classifier"


def version() -> str:
    """The version, kept in package.xml only (ROS reads it there; the package's __version__ from the install)."""
    return ElementTree.parse("package.xml").getroot().findtext("version").strip()


def pinned(path: str) -> list[str]:
    """The requirements of one file (versions are pinned there, once)."""
    with open(path) as f:
        return [line.split("#")[0].strip() for line in f if line.split("#")[0].strip()]


setup(
    name=PACKAGE,
    version=version(),
    packages=find_packages(exclude=["test", "benchmarks"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
        (f"share/{PACKAGE}/config/robots", glob("config/robots/*.yaml")),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.py")),
        (f"share/{PACKAGE}/models", glob("models/*.safetensors") + glob("models/*.md")),
    ],
    install_requires=["setuptools"],
    extras_require={"test": ["pytest", "hypothesis"], "ray": pinned("requirements-ray.txt")},
    zip_safe=True,
    maintainer="terrain_classifier developers",
    maintainer_email="terrain-classifier@example.com",
    description="Step-by-step terrain classification for the DyRET quadruped (stateful GRU).",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "terrain = terrain_classifier.entry:terrain",
            "classifier_node = terrain_classifier.entry:classifier_node",
        ],
    },
)
