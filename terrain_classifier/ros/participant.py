"""The classifier node's own Fast DDS profile (Fast DDS is ROS 2's default RMW): unicast ports of
its own (a restarted node does not inherit a killed one's), UDP only (a publisher cannot hang on a
dead node's shared-memory port, eProsima/Fast-DDS#6485), a 4 MiB receive buffer for bursts, and a
throwaway participant at start-up so that every publisher's first answer reaches the node.

Written at start-up and deleted once the participant exists; ``TERRAIN_OWN_PARTICIPANT_ID=0`` turns
it off, and a user's own Fast DDS profile and other RMWs are left alone. Why each part, and what was
measured: docs/node.md, "The node's Fast DDS profile".
"""

from __future__ import annotations

import contextlib
import os
import socket
import tempfile
import time
from collections.abc import Iterable, Iterator, MutableMapping
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from rclpy.node import Node

# Fast DDS's well-known ports (RTPS spec defaults): unicast metatraffic and user data of participant p
# in domain d are PORT_BASE + DOMAIN_GAIN * d + 10 (or 11) + PARTICIPANT_GAIN * p
PORT_BASE, DOMAIN_GAIN, PARTICIPANT_GAIN, UNICAST_OFFSETS = 7400, 250, 2, (10, 11)
MAX_PARTICIPANT_ID = 119  # the highest whose ports stay inside the domain's block of 250
SWITCH = "TERRAIN_OWN_PARTICIPANT_ID"  # "0": no profile of the node's own (ports and transport left to Fast DDS)
PROFILE_VARS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")
EXTERNAL = """
          <udpv4 externality="1" cost="0" mask="{mask}"><address>{address}</address><port>{port}</port></udpv4>"""
NUDGE_SWITCH = "TERRAIN_DISCOVERY_NUDGE"  # "1" (default): ports, external locators, nudge(); "0": the ID itself
RECEIVE_BUFFER_BYTES = 4 * 1024 * 1024  # each UDP socket's receive buffer the node's profile asks for
RMEM_MAX = Path("/proc/sys/net/core/rmem_max")  # the kernel's cap on a socket's receive buffer (Linux)
# The node's profile. Its one transport is UDPv4 with a larger receive buffer, named here since Fast
# DDS applies <listenSocketBufferSize> only to its builtin transports, which the RMW replaces with
# its own under ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (measured: 208 KiB there with it). The slots:
# {participant} a <participantID> or nothing, {user}/{meta} a <port> or nothing, {external} the
# external locators or nothing.
PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>terrain_classifier_udp</transport_id>
      <type>UDPv4</type>
      <receiveBufferSize>{buffer}</receiveBufferSize>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="terrain_classifier" is_default_profile="true">
    <rtps>{participant}
      <userTransports><transport_id>terrain_classifier_udp</transport_id></userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
      <defaultUnicastLocatorList><locator><udpv4>{user}</udpv4></locator></defaultUnicastLocatorList>
      <builtin>
        <metatrafficUnicastLocatorList><locator><udpv4>{meta}</udpv4></locator></metatrafficUnicastLocatorList>
        <metatrafficMulticastLocatorList>
          <locator><udpv4><address>239.255.0.1</address></udpv4></locator>
        </metatrafficMulticastLocatorList>{external}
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


def write_profile(domain: int, pid: int, external: bool = True) -> Path:
    """The node's profile, in a new temporary file: the unicast ports of participant ID ``pid`` in
    ``domain``, and (``external``) the discovery port also as an external locator on each of this
    host's IPv4 addresses, so that a publisher's answer to any participant of this process reaches
    the node (:func:`nudge`)."""
    meta, user = participant_ports(domain, pid)
    masks = {a: 8 if a.startswith("127.") else 24 for a in ipv4_addresses()} if external else {}
    locators = "".join(EXTERNAL.format(address=a, mask=m, port=meta) for a, m in masks.items())
    external_xml = f"""
        <metatraffic_external_unicast_locators>{locators}
        </metatraffic_external_unicast_locators>"""
    return _node_profile(user=f"<port>{user}</port>", meta=f"<port>{meta}</port>", external=external_xml)


def _node_profile(participant: str = "", user: str = "", meta: str = "", external: str = "") -> Path:
    """PROFILE with its slots filled, in a new temporary file (the caller deletes it)."""
    xml = PROFILE.format(participant=participant, user=user, meta=meta, external=external, buffer=RECEIVE_BUFFER_BYTES)
    return temp_profile("dds", xml)


def temp_profile(kind: str, xml: str) -> Path:
    """``xml`` in a new temporary file of its own (the caller deletes it)."""
    fd, name = tempfile.mkstemp(prefix=f"terrain_classifier_{kind}_", suffix=".xml")
    with os.fdopen(fd, "w") as f:
        f.write(xml)
    return Path(name)


def nudging(environ: MutableMapping[str, str] = os.environ) -> bool:
    """Whether the profile with ports and external locators (:func:`write_profile`) and the
    throwaway participants at start-up are on: ``TERRAIN_DISCOVERY_NUDGE`` unset or 1 (the default
    since 2026-12-17 (ed52829)), 0 off. 2026-12-17 (8068c81) had it off by default after fresh-clone test suites lost
    foot data with it on; the same failure came with it off, and was the UDP receive buffer
    (RECEIVE_BUFFER_BYTES)."""
    value = environ.get(NUDGE_SWITCH, "1")
    if value not in ("0", "1"):
        raise ValueError(f"{NUDGE_SWITCH}={value!r}: allowed are 1 (the default: throwaway participants) and 0 (none)")
    return value == "1"


def use_node_profile(environ: MutableMapping[str, str] = os.environ) -> Path | None:
    """Point Fast DDS at the node's profile for a free participant ID picked by this process's ID:
    its ports (:func:`write_profile`), or with ``TERRAIN_DISCOVERY_NUDGE=0`` that ID itself; call it
    before the first node is created. Returns the profile written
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
    # TERRAIN_DISCOVERY_NUDGE=0: the participant ID itself set, no external locators (as on 2026-12-17 (1f3e23a))
    path = (
        write_profile(domain, pid)
        if nudging(environ)
        else _node_profile(participant=f"\n      <participantID>{pid}</participantID>")
    )
    for v in PROFILE_VARS:
        environ[v] = str(path)
    return path


def receive_buffer_cap(path: Path | None = None) -> int | None:
    """``net.core.rmem_max`` when it is below RECEIVE_BUFFER_BYTES (the kernel then gives the node's
    sockets that much, silently), else None; None too where it cannot be read (not Linux)."""
    try:
        cap = int((path or RMEM_MAX).read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return None
    return cap if cap < RECEIVE_BUFFER_BYTES else None


def ipv4_addresses() -> list[str]:
    """This host's IPv4 interface addresses, loopback first (Linux: SIOCGIFADDR per interface)."""
    import fcntl
    import struct

    found = ["127.0.0.1"]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for _, name in socket.if_nameindex():
            try:
                packed = fcntl.ioctl(s.fileno(), 0x8915, struct.pack("256s", name[:15].encode()))  # SIOCGIFADDR
            except OSError:  # no IPv4 address
                continue
            address = socket.inet_ntoa(packed[20:24])
            if address not in found:
                found.append(address)
    return found


def topics_without_publisher(node: Node, topics: Iterable[str], wait_s: float) -> list[str]:
    """The topics still without a publisher in ``node``'s DDS graph after up to ``wait_s`` (polled
    every 10 ms; empty once every topic has one)."""
    end = time.monotonic() + wait_s
    while True:
        missing = [t for t in topics if node.count_publishers(t) == 0]
        if not missing or time.monotonic() >= end:
            return missing
        time.sleep(0.01)


@contextlib.contextmanager
def nudge() -> Iterator[None]:
    """A throwaway participant for the block's length, made after the node's own (call it once the
    node exists). Every publisher answers it, a participant it has not seen, with its announcement,
    and sends that to every locator the throwaway announces: the profile's external locators name
    the node's own discovery port, which the node now listens on. So the node hears the answer it
    may have missed at its start (module docstring)."""
    import rclpy

    context = rclpy.Context()
    rclpy.init(args=[], context=context)
    try:
        node = rclpy.create_node(
            "terrain_classifier_discovery_nudge", context=context, enable_rosout=False, start_parameter_services=False
        )
        try:
            yield
        finally:
            node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
