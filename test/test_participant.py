"""The node's own Fast DDS profile (ros/participant.py): the ports of a free participant ID, UDP
locators only, the throwaway participant's answers reaching the node's port, and the user's own
Fast DDS profile or another RMW left alone."""

from __future__ import annotations

import os
import socket
import time
from pathlib import Path
from xml.etree import ElementTree

import pytest

from benchmarks.restarts import announce_every
from terrain_classifier.ros.participant import (
    NUDGE_SWITCH,
    PROFILE_VARS,
    RECEIVE_BUFFER_BYTES,
    SWITCH,
    free_participant_id,
    participant_ports,
    receive_buffer_cap,
    use_node_profile,
    write_profile,
)

NS = {"e": "http://www.eprosima.com"}


def _own_udp_transport(profile: Path) -> None:
    """The profile's one transport is its own UDPv4 with RECEIVE_BUFFER_BYTES of receive buffer, used
    instead of the builtin ones (which the RMW replaces under LOCALHOST, buffer size and all)."""
    root = ElementTree.parse(profile).getroot()
    descriptors = root.findall("e:transport_descriptors/e:transport_descriptor", NS)
    assert [d.findtext("e:type", None, NS) for d in descriptors] == ["UDPv4"]
    assert descriptors[0].findtext("e:receiveBufferSize", None, NS) == str(RECEIVE_BUFFER_BYTES)
    rtps = root.find("e:participant/e:rtps", NS)
    assert rtps is not None
    assert rtps.findtext("e:userTransports/e:transport_id", None, NS) == descriptors[0].findtext(
        "e:transport_id", None, NS
    )
    assert rtps.findtext("e:useBuiltinTransports", None, NS) == "false"


def test_the_receive_buffer_cap_is_read_from_the_kernel(tmp_path: Path) -> None:
    rmem = tmp_path / "rmem_max"
    rmem.write_text("212992\n")  # a stock kernel's cap: the node gets that, and warns
    assert receive_buffer_cap(rmem) == 212992
    rmem.write_text(f"{RECEIVE_BUFFER_BYTES}\n")
    assert receive_buffer_cap(rmem) is None
    rmem.write_text("not a number")
    assert receive_buffer_cap(rmem) is None
    assert receive_buffer_cap(tmp_path / "missing") is None  # not Linux: nothing to say


def test_ports_are_fast_dds_well_known_ports() -> None:
    assert participant_ports(0, 0) == (7410, 7411)  # the first participant of domain 0
    assert participant_ports(17, 3) == (7400 + 250 * 17 + 10 + 6, 7400 + 250 * 17 + 11 + 6)


def test_an_id_whose_port_is_taken_is_skipped() -> None:
    domain = 40 + os.getpid() % 50
    start = free_participant_id(domain, 7)
    assert start is not None
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as held:  # another participant's port
        held.bind(("", participant_ports(domain, start)[1]))
        other = free_participant_id(domain, start)
        assert other is not None and other != start


def test_profile_written_for_fast_dds_only_and_never_over_the_users(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert use_node_profile({"ROS_DOMAIN_ID": "3", SWITCH: "0"}) is None  # switched off
    with pytest.raises(ValueError, match="allowed are 1 .* and 0"):
        use_node_profile({SWITCH: "off"})  # not a silent "on"
    env = {"ROS_DOMAIN_ID": str(40 + os.getpid() % 50), NUDGE_SWITCH: "0"}  # on by default; no throwaways
    profile = use_node_profile(env)
    assert profile is not None
    try:
        assert all(env[v] == str(profile) for v in PROFILE_VARS)
        rtps = ElementTree.parse(profile).getroot().find("e:participant/e:rtps", NS)
        assert rtps is not None and rtps.find("e:participantID", NS) is not None  # without them: the ID itself
        _own_udp_transport(profile)
        assert rtps.find("e:builtin/e:metatraffic_external_unicast_locators", NS) is None
        # UDPv4 unicast locators only, for user data and discovery: no shared-memory port for the node
        for path in ("e:defaultUnicastLocatorList", "e:builtin/e:metatrafficUnicastLocatorList"):
            locators = rtps.findall(f"{path}/e:locator", NS)
            assert [[child.tag for child in loc] for loc in locators] == [[f"{{{NS['e']}}}udpv4"]]
        # and the multicast locator Fast DDS adds by default only when no unicast one is given
        multicast = rtps.findtext("e:builtin/e:metatrafficMulticastLocatorList/e:locator/e:udpv4/e:address", None, NS)
        assert multicast == "239.255.0.1"
    finally:
        profile.unlink()
    assert use_node_profile({"RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"}) is None
    assert use_node_profile({"FASTRTPS_DEFAULT_PROFILES_FILE": "/etc/mine.xml"}) is None
    (tmp_path / "DEFAULT_FASTRTPS_PROFILES.xml").write_text("<profiles/>")
    mine: dict[str, str] = {}
    assert use_node_profile(mine) is None and mine == {}


@pytest.mark.parametrize("domain", ["x", ""])
def test_a_bad_domain_is_left_to_rclpy(domain: str) -> None:
    env = {"ROS_DOMAIN_ID": domain}
    profile = use_node_profile(env)
    if profile is not None:  # "" is domain 0
        profile.unlink()
    assert (profile is None) == (domain == "x")


def test_announcement_profile_carries_its_period_and_refuses_a_bad_one() -> None:
    env: dict[str, str] = {}
    profile = announce_every(0.25, env)
    try:
        assert all(env[v] == str(profile) for v in PROFILE_VARS)
        period = (
            ElementTree.parse(profile)
            .getroot()
            .find("e:participant/e:rtps/e:builtin/e:discovery_config/e:leaseAnnouncement", NS)
        )
        assert period is not None
        assert [period.findtext(f"e:{k}", namespaces=NS) for k in ("sec", "nanosec")] == ["0", "250000000"]
    finally:
        profile.unlink()
    for bad in (0.0, -1.0, 1e9):
        with pytest.raises(ValueError, match="allowed are 0.05 to 3600 s"):
            announce_every(bad, {})


SUBNET_PUBLISHER = """
import time
import rclpy
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node("subnet_publisher")
pub = node.create_publisher(String, "/subnet_check", 10)
while True:
    pub.publish(String(data="x"))
    time.sleep(0.05)
"""

SUBNET_SUBSCRIBER = """
import os, time
from terrain_classifier.ros.participant import use_node_profile
profile = use_node_profile()
import rclpy
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node("subnet_subscriber")
if profile is not None:
    profile.unlink()  # as the node does once its participant exists
got = []
node.create_subscription(String, "/subnet_check", got.append, 10)
deadline = time.monotonic() + 15
while not got and time.monotonic() < deadline:
    rclpy.spin_once(node, timeout_sec=0.1)
fds = [os.readlink(f"/proc/self/fd/{f}") for f in os.listdir("/proc/self/fd") if os.path.islink(f"/proc/self/fd/{f}")]
print("RESULT", bool(got), profile is not None, sum(f.startswith("/dev/shm/fastrtps_port") for f in fds))
"""


def _subnet_run(own_profile: bool, domain: int) -> tuple[bool, bool, int]:
    """A default publisher and a subscriber, the latter with the node's profile or without, under
    SUBNET discovery (a robot's default): did it receive, did it use the profile, its SHM ports."""
    import subprocess
    import sys

    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET")
    env[SWITCH] = "1" if own_profile else "0"
    for v in PROFILE_VARS:
        env.pop(v, None)
    pub = subprocess.Popen([sys.executable, "-c", SUBNET_PUBLISHER], env=env)
    try:
        out = subprocess.run(
            [sys.executable, "-c", SUBNET_SUBSCRIBER], env=env, capture_output=True, text=True, timeout=60
        ).stdout
    finally:
        pub.kill()
        pub.wait()
    line = next(x for x in out.splitlines() if x.startswith("RESULT"))
    _, got, used, shm = line.split()
    return got == "True", used == "True", int(shm)


def test_the_node_profile_discovers_on_the_subnet_as_the_default_does() -> None:
    """Unicast locators of the node's own turn off Fast DDS's default multicast discovery locator
    unless the profile lists it (a first version of the profile did not: under SUBNET the node then
    discovered nothing). Skipped where SUBNET discovery does not work on this machine at all."""
    domain = 150 + os.getpid() % 60
    got, used, _ = _subnet_run(False, domain)
    if not got:
        pytest.skip("SUBNET discovery finds nothing on this machine even without the node's profile")
    assert not used
    assert _subnet_run(True, domain + 1) == (True, True, 0)  # received, with the profile, no SHM port


NUDGE_PUBLISHER = """
import time
import rclpy
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node("nudge_publisher")
pub = node.create_publisher(String, "/nudge_check", 10)
print("up", flush=True)
while True:
    time.sleep(0.1)
"""

NUDGE_ONLY = """
import time
from terrain_classifier.ros.participant import nudge
with nudge():
    time.sleep(1.5)
"""


def _spdp_from_others(sock: socket.socket, seconds: float) -> int:
    """RTPS datagrams carrying a participant announcement (DATA to the SPDP reader) that reach
    ``sock`` within ``seconds``."""
    sock.settimeout(0.1)
    end, n = time.monotonic() + seconds, 0
    while time.monotonic() < end:
        try:
            data = sock.recv(65536)
        except TimeoutError:
            continue
        n += data[:4] == b"RTPS" and bytes.fromhex("000100c7") in data
    return n


@pytest.mark.parametrize(("external", "publisher"), [(True, True), (False, True), (True, False)])
def test_a_publisher_answers_the_throwaway_participant_on_the_node_port(external: bool, publisher: bool) -> None:
    """What ros/participant.nudge rests on: a throwaway participant with the node's profile, made
    while the node holds its discovery port, makes a publisher send its announcement to that port
    (the profile's external locators). Nothing else sends there: none without the external
    locators, none from the throwaway itself without a publisher."""
    import subprocess
    import sys

    domain = 100 + os.getpid() % 30 + 30 * (2 * external + publisher)
    pid = free_participant_id(domain, 60)  # above the participant IDs that Fast DDS's initial peers cover
    assert pid is not None
    profile = write_profile(domain, pid, external)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    for v in PROFILE_VARS:
        env.pop(v, None)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as node_port:  # the node, listening
        node_port.bind(("", participant_ports(domain, pid)[0]))
        code = NUDGE_PUBLISHER if publisher else "import time; print('up', flush=True); time.sleep(60)"
        pub = subprocess.Popen([sys.executable, "-c", code], env=env, stdout=subprocess.PIPE, text=True)
        try:
            assert pub.stdout is not None and pub.stdout.readline().strip() == "up"  # its participant made
            throwaway = subprocess.Popen(
                [sys.executable, "-c", NUDGE_ONLY], env=env | {v: str(profile) for v in PROFILE_VARS}
            )
            got = _spdp_from_others(node_port, 4.0)
            assert throwaway.wait(30) == 0
        finally:
            pub.kill()
            pub.wait()
            profile.unlink()
    assert (got > 0) == (external and publisher)


@pytest.mark.parametrize("switch", [None, "1"], ids=["default", "switch-1"])
def test_the_profile_names_ports_and_external_locators_unless_switched_off(switch: str | None) -> None:
    with pytest.raises(ValueError, match="allowed are 1 .* and 0"):
        use_node_profile({NUDGE_SWITCH: "yes"})
    env = {"ROS_DOMAIN_ID": str(40 + os.getpid() % 50)} | ({NUDGE_SWITCH: switch} if switch else {})
    profile = use_node_profile(env)
    assert profile is not None
    try:
        rtps = ElementTree.parse(profile).getroot().find("e:participant/e:rtps", NS)
        # no participant ID (a set one allows one participant per process: no throwaway beside the
        # node), but the ports of a free one
        assert rtps is not None and rtps.find("e:participantID", NS) is None
        _own_udp_transport(profile)
        ports = []
        for path in ("e:builtin/e:metatrafficUnicastLocatorList", "e:defaultUnicastLocatorList"):
            locators = rtps.findall(f"{path}/e:locator", NS)
            assert [[child.tag for child in loc] for loc in locators] == [[f"{{{NS['e']}}}udpv4"]]
            ports.append(int(locators[0].findtext("e:udpv4/e:port", None, NS)))
        domain = int(env["ROS_DOMAIN_ID"])
        assert any(participant_ports(domain, pid) == tuple(ports) for pid in range(120))
        # the discovery port again as an external locator, on loopback first
        external = rtps.findall("e:builtin/e:metatraffic_external_unicast_locators/e:udpv4", NS)
        assert external[0].findtext("e:address", None, NS) == "127.0.0.1"
        assert {int(x.findtext("e:port", None, NS)) for x in external} == {ports[0]}
    finally:
        profile.unlink()
