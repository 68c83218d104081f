"""DDS ports of its own for a (re)started node (Fast DDS, ROS 2's default RMW).

Fast DDS gives a new participant the lowest free participant ID, and with it its unicast ports. A
node killed and started again at once (a crash and a launch respawn) so takes the killed
participant's ports, while every publisher still holds the killed participant until its lease
runs out (20 s by default). Measured (benchmarks/restart.py, best effort, 2026-12-14): the new node
then received nothing for 1.3-2.4 s after both sides had matched in 4 of 5 restarts, and lost the
first step it should have published in about half of them; with a participant ID of its own, its
first message came 1-8 ms after the match in 5 of 5, and no step was lost. So the node starts from
a free participant ID picked by its process ID (``TERRAIN_OWN_PARTICIPANT_ID=0`` in its environment
turns that off). A user's own Fast DDS profile (the environment's profile file, or
DEFAULT_FASTRTPS_PROFILES.xml in the working directory) and other RMWs are left alone.
"""

from __future__ import annotations

import os
import socket
import tempfile
from collections.abc import MutableMapping
from pathlib import Path

# Fast DDS's well-known ports (RTPS spec defaults): unicast metatraffic and user data of participant p
# in domain d are PORT_BASE + DOMAIN_GAIN * d + 10 (or 11) + PARTICIPANT_GAIN * p
PORT_BASE, DOMAIN_GAIN, PARTICIPANT_GAIN, UNICAST_OFFSETS = 7400, 250, 2, (10, 11)
MAX_PARTICIPANT_ID = 119  # the highest whose ports stay inside the domain's block of 250
SWITCH = "TERRAIN_OWN_PARTICIPANT_ID"  # "0": leave the participant ID to Fast DDS
PROFILE_VARS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")
PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com">
  <participant profile_name="terrain_classifier" is_default_profile="true">
    <rtps><participantID>{pid}</participantID></rtps>
  </participant>
</profiles>
"""


def participant_ports(domain: int, participant_id: int) -> tuple[int, int]:
    base = PORT_BASE + DOMAIN_GAIN * domain + PARTICIPANT_GAIN * participant_id
    return base + UNICAST_OFFSETS[0], base + UNICAST_OFFSETS[1]


def _udp_port_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("", port))
        except OSError:
            return False
    return True


def free_participant_id(domain: int, start: int) -> int | None:
    """The first participant ID from ``start`` on (wrapping) whose unicast ports are free, or None."""
    for k in range(MAX_PARTICIPANT_ID + 1):
        pid = (start + k) % (MAX_PARTICIPANT_ID + 1)
        if all(_udp_port_free(p) for p in participant_ports(domain, pid)):
            return pid
    return None


def use_own_participant_id(environ: MutableMapping[str, str] = os.environ) -> Path | None:
    """Point Fast DDS at a profile with a free participant ID picked by this process's ID (call it
    before rclpy.init). Returns the profile written (the caller deletes it at exit), or None when
    it is switched off, the RMW is not Fast DDS, the user has a profile, or no ID is free."""
    switch = environ.get(SWITCH, "1")
    if switch not in ("0", "1"):
        raise ValueError(
            f"{SWITCH}={switch!r}: allowed are 1 (the default: a free participant ID) and 0 (Fast DDS picks)"
        )
    if switch == "0":
        return None
    if environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp") != "rmw_fastrtps_cpp":
        return None
    if any(environ.get(v) for v in PROFILE_VARS) or Path("DEFAULT_FASTRTPS_PROFILES.xml").exists():
        return None
    try:
        domain = int(environ.get("ROS_DOMAIN_ID", "0") or 0)
    except ValueError:
        return None  # rclpy says what is wrong with it
    pid = free_participant_id(domain, os.getpid() % (MAX_PARTICIPANT_ID + 1))
    if pid is None:
        return None
    fd, name = tempfile.mkstemp(prefix="terrain_classifier_dds_", suffix=".xml")
    with os.fdopen(fd, "w") as f:
        f.write(PROFILE.format(pid=pid))
    for v in PROFILE_VARS:
        environ[v] = name
    return Path(name)
