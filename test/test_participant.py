"""The node's own Fast DDS profile (ros/participant.py): a free participant ID, UDP locators only,
and the user's own Fast DDS profile or another RMW left alone."""

from __future__ import annotations

import os
import socket
from pathlib import Path
from xml.etree import ElementTree

import pytest

from terrain_classifier.ros.participant import (
    PROFILE_VARS,
    SWITCH,
    free_participant_id,
    participant_ports,
    use_node_profile,
)

NS = {"e": "http://www.eprosima.com"}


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
    env = {"ROS_DOMAIN_ID": str(40 + os.getpid() % 50)}  # on by default
    profile = use_node_profile(env)
    assert profile is not None
    try:
        assert all(env[v] == str(profile) for v in PROFILE_VARS)
        rtps = ElementTree.parse(profile).getroot().find("e:participant/e:rtps", NS)
        assert rtps is not None and rtps.find("e:participantID", NS) is not None
        # UDPv4 unicast locators only, for user data and discovery: no shared-memory port for the node
        for path in ("e:defaultUnicastLocatorList", "e:builtin/e:metatrafficUnicastLocatorList"):
            locators = rtps.findall(f"{path}/e:locator", NS)
            assert [[child.tag for child in loc] for loc in locators] == [[f"{{{NS['e']}}}udpv4"]]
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
