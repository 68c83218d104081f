"""How soon a restarted classifier_node is back, and whether its death hangs the publisher: a
publisher streams synthetic DyRET messages (a touchdown every 2 s of stamps, steps of 2 s); the node
is started, timed, killed with SIGKILL and started again, ``--trials`` times; prints and writes JSON.

    python benchmarks/restart.py [--trials 5] [--reliable] [--rate 100] [--pause 1.0] [--before]
        [--announce S] [--retries N] --json FILE

Per trial: seconds from process start to the node reporting every input's publisher matched on its
side (its ``publishers <topic>`` on /diagnostics) and to every publisher matching it (publisher
matched events), which step it published first: the first touchdown after both (the step in
progress when it came up cannot be whole), or a later one; and the Fast DDS shared-memory ports the
node held. ``--reliable``: reliable QoS on both sides, 10,000 deep (as benchmarks/soak.py and the
DDS tests); default: the node's sensor-data QoS (best effort), as on a robot. ``--rate``: messages
per second per topic (5 topics); ``--pause``: seconds from the kill to the next start (0: at once,
as a respawn). ``--before``: each node gets a profile with its participant ID only, as before
2026-12-17 (1f3e23a), so it also listens on shared memory. ``--announce S``: the publishers' process announces
its participant every S seconds (Fast DDS: 3 s): how long a node that missed the publishers' first
announcement waits for the next. ``--retries N``: the node's ``discovery_retries`` (0: no throwaway
participant when an input has no publisher soon after start; ros/participant.nudge), with
TERRAIN_DISCOVERY_NUDGE=1 (the default since 2026-12-17 (ed52829)) set for it; default: the node's own (3).

The trials run in a child process, watched: a publisher blocked in publish() holds the GIL, so the
child can say nothing. When no trial has ended for ``--watchdog`` seconds the child is killed and
the JSON says after how many restarts the publisher hung (``publisher_hung_after``); with
``--before`` at ``--rate 1000 --pause 0`` that is Fast DDS 2.14's shared-memory hang
(ros/participant.py).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import threading
import time

from terrain_classifier.files import write_json

TRIAL = "TRIAL "  # a line of the child's: one trial, as JSON


def child(a: argparse.Namespace) -> None:
    from restarts import restart_trials  # beside this script

    def report(trial: dict) -> None:
        print(TRIAL + json.dumps(trial), flush=True)

    restart_trials(
        a.trials,
        a.reliable,
        a.latched,
        a.rate,
        a.pause,
        a.before,
        report=report,
        announce_s=a.announce,
        discovery_retries=a.retries,
    )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--trials", type=int, default=5)
    p.add_argument("--reliable", action="store_true")
    p.add_argument("--latched", action="store_true", help="read terrain/step transient-local")
    p.add_argument("--rate", type=float, default=100.0, help="messages per second per topic")
    p.add_argument("--pause", type=float, default=1.0, help="seconds from the kill to the next start")
    p.add_argument("--before", action="store_true", help="the node's DDS profile as before 2026-12-17 (1f3e23a)")
    p.add_argument("--announce", type=float, help="the publishers' participant announcement period, s")
    p.add_argument("--retries", type=int, help="the node's discovery_retries (default: its own, 3)")
    p.add_argument("--watchdog", type=float, default=60.0, help="seconds without a trial ending: hung")
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--json")
    a = p.parse_args()
    for name, v, lo in (("--trials", a.trials, 1), ("--rate", a.rate, 1.0), ("--watchdog", a.watchdog, 10.0)):
        if v < lo:
            p.error(f"{name} {v}: must be at least {lo}")
    if a.pause < 0:
        p.error(f"--pause {a.pause}: must be 0 or more")
    if a.retries is not None and not 0 <= a.retries <= 10:
        p.error(f"--retries {a.retries}: allowed are 0 to 10")
    if a.announce is not None and not 0.05 <= a.announce <= 3600:
        p.error(f"--announce {a.announce}: allowed are 0.05 to 3600 s")
    if a.child:
        child(a)
        return
    if not a.json:
        p.error("--json FILE is required")
    proc = subprocess.Popen([sys.executable, *sys.argv, "--child"], stdout=subprocess.PIPE, text=True)
    trials: list[dict] = []
    last = [time.monotonic()]

    def read() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            if line.startswith(TRIAL):
                trials.append(json.loads(line[len(TRIAL) :]))
                last[0] = time.monotonic()
            else:
                print(line, end="", flush=True)

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    hung = None
    while proc.poll() is None:
        if time.monotonic() - last[0] > a.watchdog:
            hung = len(trials)
            proc.kill()
            print(f"no trial ended for {a.watchdog:.0f} s: the publisher hung after {hung} restarts", flush=True)
            break
        time.sleep(0.5)
    proc.wait()
    reader.join(5.0)
    lost = [t["steps_lost_after_up"] for t in trials]
    out = {
        "reliable": a.reliable,
        "rate_hz": a.rate,
        "pause_s": a.pause,
        "before": a.before,
        "publishers_announce_s": a.announce,
        "discovery_retries": a.retries,
        "trials": trials,
        "publisher_hung_after": hung,
        "child_exit": proc.returncode,
        "node_matched_s": [t["matched_s"] for t in trials],
        "node_discovery_retried": [t["node_diagnostics"].get("discovery retried") for t in trials],
        "steps_lost_after_up": lost,
        "shm_ports": [t["shm_ports"] for t in trials],
        "profiles_left": trials[-1]["profiles_left"] if trials else None,
    }
    print(json.dumps({k: v for k, v in out.items() if k != "trials"}))
    write_json(a.json, out)


if __name__ == "__main__":
    main()
