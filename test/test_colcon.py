"""Both packages built by colcon as a ROS install builds them, into a workspace of their own: the
installed layout, and the installed classifier_node (install/, its installed parameter file and
shipped model, the environment install/setup.bash gives) classifying a bag played to it over Fast
DDS, its terrain_classifier_msgs messages received in other processes equal to ``terrain replay``."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from terrain_classifier.core.modelfile import load_model_file
from terrain_classifier.data.simulate import simulate_walk
from terrain_classifier.replay import replay_bag
from terrain_classifier.resources import DEFAULT_MODEL_NAME
from terrain_classifier.ros.live import ResultListener, run_live, use_local_dds

ROOT = Path(__file__).resolve().parents[1]
COLCON = shutil.which("colcon", path=str(Path(sys.executable).parent))


def colcon_build(ws: Path, env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    """``colcon build`` of both packages (the messages package lies inside the classifier's folder,
    where colcon's discovery does not look: --base-paths names both)."""
    assert COLCON is not None
    cmd = [COLCON, "build", "--base-paths", str(ROOT), str(ROOT / "terrain_classifier_msgs"),
           "--build-base", str(ws / "build"), "--install-base", str(ws / "install"),
           "--cmake-args", "-DBUILD_TESTING=OFF", f"-DPython3_EXECUTABLE={sys.executable}"]  # fmt: skip
    return subprocess.run(cmd, cwd=ws, env=env, capture_output=True, text=True, timeout=600)


def wheels_env() -> dict[str, str]:
    """This venv as the ROS underlay (the wheels install under it: AMENT_PREFIX_PATH and
    CMAKE_PREFIX_PATH are the venv, its bin first on PATH)."""
    bin_dir = str(Path(sys.executable).parent)
    return dict(os.environ, AMENT_PREFIX_PATH=sys.prefix, CMAKE_PREFIX_PATH=sys.prefix,
                PATH=f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}")  # fmt: skip


@pytest.mark.skipif(COLCON is None, reason="colcon is not installed (requirements.txt)")
def test_colcon_builds_both_and_the_installed_node_equals_replay(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)  # not the checkout: `python -c` would import the package from the working folder
    ws = tmp_path / "ws"
    ws.mkdir()
    use_local_dds()  # this process's domain, which the installed processes inherit below
    env = wheels_env()
    built = colcon_build(ws, env)
    assert built.returncode == 0, built.stdout[-3000:] + built.stderr[-3000:]
    assert "Summary: 2 packages finished" in built.stdout, built.stdout
    install = ws / "install"
    share = install / "terrain_classifier" / "share" / "terrain_classifier"
    node = install / "terrain_classifier" / "lib" / "terrain_classifier" / "classifier_node"
    index = "share/ament_index/resource_index/packages"
    for f in (node, share / "package.xml", share / "config/classifier.yaml", share / "launch/classifier.launch.py",
              share / "models" / DEFAULT_MODEL_NAME, share / "config/robots/dyret.yaml",
              install / "terrain_classifier" / index / "terrain_classifier",
              install / "terrain_classifier_msgs/share/terrain_classifier_msgs/msg/TerrainStep.msg",
              install / "terrain_classifier_msgs" / index / "terrain_classifier_msgs"):  # fmt: skip
        assert f.exists(), f
    # the environment sourcing install/setup.bash gives (AMENT_PREFIX_PATH set first: the venv has no setup file)
    sourced = subprocess.run(["bash", "-c", f"source {install / 'setup.bash'} && env -0"], env=env,
                             capture_output=True, text=True, timeout=60)  # fmt: skip
    assert sourced.returncode == 0, sourced.stderr
    node_env = dict(x.split("=", 1) for x in sourced.stdout.split("\0") if "=" in x)
    where = subprocess.run(
        [sys.executable, "-c", "import terrain_classifier, terrain_classifier_msgs.msg as m; "
         "print(terrain_classifier.__file__); print(m.__file__)"],
        env=node_env, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert where.returncode == 0, where.stderr
    assert all(line.startswith(str(install)) for line in where.stdout.split()), where.stdout  # the installed copies

    model = share / "models" / DEFAULT_MODEL_NAME
    bag = simulate_walk(tmp_path / "walk", ["grass", "sand", "gravel"], 2, speed=5, seed=31)
    offline = replay_bag(load_model_file(model), bag).steps
    listener = ResultListener({**node_env, "PYTHONUNBUFFERED": "1"})  # a consumer with the installed messages
    try:
        live, log = run_live(bag, model, rate=4.0, node_command=[str(node)], node_env=node_env,
                             params_file=share / "config" / "classifier.yaml")  # fmt: skip
    finally:
        listener.stop()
    assert any("model " in line and str(model) in line for line in log), log[:20]  # the installed node, its model
    for got in (live, listener.steps):
        assert len(got) == len(offline) >= 5, (len(got), len(offline), log[-20:])
        for a, b in zip(got, offline):
            assert abs(a["start"] - b["start"]) < 1e-9 and abs(a["end"] - b["end"]) < 1e-9, (a, b)
            assert a["stamp"] == a["end"] and a["label"] == b["label"] and a["samples"] == b["samples"]
            assert a["probabilities"].keys() == b["probabilities"].keys()
            assert all(abs(a["probabilities"][c] - b["probabilities"][c]) < 1e-5 for c in a["probabilities"]), (a, b)
