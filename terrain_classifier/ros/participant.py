"""The classifier node's own Fast DDS profile (Fast DDS is ROS 2's default RMW): a free participant
ID, and UDP, not shared memory, to receive on.

- **Participant ID.** Fast DDS gives a new participant the lowest free participant ID, and with it
  its unicast ports. A node killed and started again at once (a crash and a launch respawn) so
  takes the killed participant's ports, while every publisher still holds the killed participant
  until its lease runs out (20 s by default). Measured (benchmarks/restart.py, best effort,
  2026-12-14): the new node then received nothing for 1.3-2.4 s after both sides had matched in 4
  of 5 restarts; with a participant ID of its own, its first message came 1-8 ms after the match
  in 5 of 5. So the node takes a free participant ID picked by its process ID.
- **No shared-memory listening ports.** With Fast DDS 2.14 (Jazzy) a publisher whose subscriber is
  killed (SIGKILL, a crash, the OOM killer) while it sends to that subscriber's shared-memory port
  can block in publish() for good: the stack is SharedMemManager::Port::try_push ->
  regenerate_port -> a lock it never gets (eProsima/Fast-DDS#6485). Measured (benchmarks/
  shm_hang.py, 2026-12-17): a publisher of 5 topics at 1,000 messages/s each hung for good after 7
  restarts of a subscriber listening on shared memory in one of two runs (16 in the other), and
  ran 16 of 16 in both runs with this profile's subscriber. A robot's sensor drivers must
  not hang because the classifier crashed, so the node lists only UDPv4 unicast locators (any
  interface: its discovery range is unchanged); Fast DDS then opens no shared-memory port for it
  and publishers send to it over UDP. Given unicast locators, Fast DDS no longer adds its default
  multicast discovery locator, so the profile lists that too (239.255.0.1, the port left to Fast
  DDS): without it the node discovered nothing under SUBNET discovery, a robot's default
  (test_participant checks it; under LOCALHOST the RMW drops multicast itself).

The profile is written at start-up and deleted once the participant exists (the node deletes it
again at exit), so a killed node leaves none behind. ``TERRAIN_OWN_PARTICIPANT_ID=0`` in the node's
environment turns the profile off. A user's own Fast DDS profile (the environment's profile file,
or DEFAULT_FASTRTPS_PROFILES.xml in the working directory) and other RMWs are left alone.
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
SWITCH = "TERRAIN_OWN_PARTICIPANT_ID"  # "0": no profile of the node's own (the ID and the transport left to Fast DDS)
PROFILE_VARS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")
PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com">
  <participant profile_name="terrain_classifier" is_default_profile="true">
    <rtps>
      <participantID>{pid}</participantID>
      <defaultUnicastLocatorList><locator><udpv4/></locator></defaultUnicastLocatorList>
      <builtin>
        <metatrafficUnicastLocatorList><locator><udpv4/></locator></metatrafficUnicastLocatorList>
        <metatrafficMulticastLocatorList>
          <locator><udpv4><address>239.255.0.1</address></udpv4></locator>
        </metatrafficMulticastLocatorList>
      </builtin>
    </rtps>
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


def use_node_profile(environ: MutableMapping[str, str] = os.environ) -> Path | None:
    """Point Fast DDS at the node's profile: a free participant ID picked by this process's ID, UDP
    unicast locators only (call it before the first node is created). Returns the profile written
    (the caller deletes it once the node exists), or None when it is switched off, the RMW is not
    Fast DDS, the user has a profile, or no ID is free."""
    switch = environ.get(SWITCH, "1")
    if switch not in ("0", "1"):
        raise ValueError(f"{SWITCH}={switch!r}: allowed are 1 (the default: the node's own DDS profile) and 0 (none)")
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


# A publisher's (or any participant's) participant announcement period, for benchmarks and for a
# robot's own processes: how long a participant that missed another's first announcement waits.
ANNOUNCE_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com">
  <participant profile_name="announce" is_default_profile="true">
    <rtps><builtin><discovery_config>
      <leaseAnnouncement><sec>{sec}</sec><nanosec>{nanosec}</nanosec></leaseAnnouncement>
    </discovery_config></builtin></rtps>
  </participant>
</profiles>
"""


def announce_every(seconds: float, environ: MutableMapping[str, str] = os.environ) -> Path:
    """Point Fast DDS at a profile announcing this process's participant every ``seconds`` (Fast DDS:
    3 s) instead; call it before the process's first node. Returns the profile (the caller deletes it)."""
    if not 0.05 <= seconds <= 3600:
        raise ValueError(f"announcement period {seconds} s: allowed are 0.05 to 3600 s")
    sec, nanosec = divmod(round(seconds * 1e9), 1_000_000_000)
    fd, name = tempfile.mkstemp(prefix="terrain_classifier_announce_", suffix=".xml")
    with os.fdopen(fd, "w") as f:
        f.write(ANNOUNCE_PROFILE.format(sec=sec, nanosec=nanosec))
    for v in PROFILE_VARS:
        environ[v] = name
    return Path(name)
