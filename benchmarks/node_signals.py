"""How fast the node stops on a signal in each lifecycle state: classifier_node started (autostart
for active, --no-autostart otherwise), brought to the state through its lifecycle services, then
SIGINT or SIGTERM; the seconds from the signal to the process's exit, and its exit status. Target
(issue 49): exit 0 within 2 s in every state, also after a configure refused for a property table
that is an alias bomb.

    python benchmarks/node_signals.py [--repeats 3] [--json node_signals.json]
"""

from __future__ import annotations

import argparse
import signal
import statistics
import tempfile
import time
from pathlib import Path

import rclpy
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.executors import SingleThreadedExecutor
from verdicts import write_verdicts  # beside this script

from terrain_classifier.resources import default_model_path
from terrain_classifier.ros.live import NodeProcess, Spinner, use_local_dds

STATES = ("unconfigured", "configuring", "inactive", "active", "configure refused")
BOMB = "\n".join(
    ["a: &a [x, x, x, x, x, x, x, x, x]"]
    + [f"{c}: &{c} [{', '.join([f'*{p}'] * 9)}]" for p, c in zip("abcdefgh", "bcdefghi")]
)


def one(state: str, signame: str, bomb: Path) -> tuple[float, int]:
    params = {"model_path": str(default_model_path())}
    if state == "configure refused":
        params["properties_path"] = str(bomb)
    proc = NodeProcess(use_local_dds(), params, () if state == "active" else ("--no-autostart",))
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("signal_benchmark", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    spinner = Spinner(executor)
    try:
        get = node.create_client(GetState, "/terrain_classifier/get_state")
        change = node.create_client(ChangeState, "/terrain_classifier/change_state")
        assert get.wait_for_service(timeout_sec=60) and change.wait_for_service(timeout_sec=60)
        configure = ChangeState.Request(transition=Transition(id=Transition.TRANSITION_CONFIGURE))
        if state in ("inactive", "configure refused"):
            change.call(configure, timeout_sec=60)
        if state == "configuring":  # the signal while the model loads: 50 ms after configure is asked
            change.call_async(configure)
            time.sleep(0.05)
        else:
            want = "unconfigured" if state == "configure refused" else state
            while get.call(GetState.Request(), timeout_sec=10).current_state.label != want:
                time.sleep(0.01)
        t = time.perf_counter()
        proc.proc.send_signal(getattr(signal, signame))
        code = proc.proc.wait(timeout=60)
        return time.perf_counter() - t, code
    finally:
        spinner.stop()
        rclpy.try_shutdown(context=context)
        proc.stop()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", default="node_signals.json")
    args = ap.parse_args()
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        bomb = Path(tmp) / "bomb.yaml"
        bomb.write_text(BOMB)
        for state in STATES:
            for signame in ("SIGINT", "SIGTERM"):
                runs = [one(state, signame, bomb) for _ in range(args.repeats)]
                seconds, codes = [s for s, _ in runs], [c for _, c in runs]
                met = max(seconds) <= 2.0 and set(codes) == {0}
                results[f"{state} {signame}"] = {"median_s": statistics.median(seconds), "max_s": max(seconds),
                                                 "exits": codes, "met": met}  # fmt: skip
                print(f"{state:18s} {signame:7s} median {statistics.median(seconds):.3f} s, max {max(seconds):.3f} s, "
                      f"exits {codes}  {'met' if met else 'NOT MET'}")  # fmt: skip
    write_verdicts(args.json, results)


if __name__ == "__main__":
    main()
