"""How soon a restarted classifier_node is back: a publisher streams synthetic DyRET messages in
real time (a touchdown every 2 s of stamps, steps of 2 s); the node is started, timed, killed with
SIGKILL and started again, ``--trials`` times; prints and writes JSON.

    python benchmarks/restart.py [--trials 5] [--reliable] --json FILE

Per trial: seconds from process start to the node reporting every input's publisher matched on its
side (its ``publishers <topic>`` on /diagnostics) and to every publisher matching it (publisher
matched events), and which step it published first: the first touchdown after both (the step in
progress when it came up cannot be whole), or a later one.
``--reliable``: reliable QoS on both sides, 10,000 deep (as benchmarks/soak.py and the DDS tests);
default: the node's sensor-data QoS (best effort), as on a robot.
"""

from __future__ import annotations

import argparse

from terrain_classifier.files import write_json
from terrain_classifier.ros.live import restart_trials


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--trials", type=int, default=5)
    p.add_argument("--reliable", action="store_true")
    p.add_argument("--latched", action="store_true", help="read terrain/step transient-local")
    p.add_argument("--json", required=True)
    a = p.parse_args()
    trials = restart_trials(a.trials, a.reliable, a.latched)
    write_json(a.json, {"reliable": a.reliable, "trials": trials})


if __name__ == "__main__":
    main()
