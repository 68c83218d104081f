"""Build terrain_classifier_msgs (ament_cmake + rosidl) from the ROS 2 Jazzy wheels into a venv.

``python tools/build_msgs.py [--prefix VENV]`` (``make`` runs it once, after installing
requirements.txt): the generated Python module lands in the venv's site-packages and its libraries
in VENV/lib beside the wheels' own, with the package in the venv's ament index, so the node imports
the messages with nothing sourced. On a ROS install, ``colcon build`` builds the same package
(README). The wheels' exported CMake files name the include folders of the machine that built them
(``/opt/python/cp311-cp311/include/python3.11`` and that interpreter's numpy); they are pointed at
this interpreter's first, the one correction the wheels need (../shared/REFERENCE.md).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import time
from pathlib import Path

SOURCE = Path(__file__).resolve().parent.parent / "terrain_classifier_msgs"
BUILT_PYTHON = "/opt/python/cp311-cp311/include/python3.11"
BUILT_NUMPY = "/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include"


def correct_include_paths(prefix: Path) -> int:
    """Point the wheels' ``export_*__rosidl_generator_pyExport.cmake`` files at this interpreter's
    include folders; returns how many files were changed."""
    import numpy

    here_python, here_numpy = sysconfig.get_paths()["include"], numpy.get_include()
    changed = 0
    for f in (prefix / "share").glob("*/cmake/export_*__rosidl_generator_pyExport.cmake"):
        text = f.read_text()
        fixed = text.replace(BUILT_NUMPY, here_numpy).replace(BUILT_PYTHON, here_python)
        if fixed != text:
            f.write_text(fixed)
            changed += 1
    return changed


def build(prefix: Path, build_dir: Path) -> None:
    env = dict(os.environ, AMENT_PREFIX_PATH=str(prefix), CMAKE_PREFIX_PATH=str(prefix))
    env["PATH"] = f"{prefix / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    configure = [
        "cmake", "-S", str(SOURCE), "-B", str(build_dir), "-G", "Ninja" if shutil.which("ninja") else "Unix Makefiles",
        f"-DCMAKE_INSTALL_PREFIX={prefix}", f"-DPython3_EXECUTABLE={sys.executable}", "-DBUILD_TESTING=OFF",
        "-DCMAKE_BUILD_TYPE=Release", "-DCMAKE_INSTALL_RPATH=$ORIGIN;$ORIGIN/../../..",
    ]  # fmt: skip
    for cmd in (configure, ["cmake", "--build", str(build_dir), "-j", str(os.cpu_count() or 2)],
                ["cmake", "--install", str(build_dir)]):  # fmt: skip
        done = subprocess.run(cmd, env=env, capture_output=True, text=True)
        if done.returncode != 0:
            sys.stderr.write(done.stdout[-4000:] + done.stderr[-4000:])
            raise SystemExit(f"build_msgs: {' '.join(cmd[:2])} failed (exit {done.returncode}); output above")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--prefix", default=sys.prefix, help="the venv to install into (default: this one)")
    args = parser.parse_args()
    prefix = Path(args.prefix).resolve()
    t0 = time.monotonic()
    correct_include_paths(prefix)
    with tempfile.TemporaryDirectory(prefix="terrain_classifier_msgs-") as tmp:
        build(prefix, Path(tmp))
    print(f"built terrain_classifier_msgs into {prefix} in {time.monotonic() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
