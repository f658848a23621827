"""``shmclean.restart_profile``: the profile of a restarted process: a fresh participant id."""
from __future__ import annotations

import xml.etree.ElementTree as ET

import pytest

from tcopc_ros.ros.runner import fastdds_profile
from tcopc_ros.ros.shmclean import restart_profile

NS = "{http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles}"


@pytest.mark.parametrize("name", ["fastdds_tcopc.xml", "fastdds_tcopc_fast_fail.xml",
                                  "fastdds_udp.xml"])
def test_the_copy_is_the_profile_plus_a_participant_id(tmp_path, name):
    base = fastdds_profile(name)
    out = restart_profile(base, tmp_path / "restart.xml", 321)
    copy, orig = ET.parse(out).getroot(), ET.parse(base).getroot()
    rtps = copy.find(f"{NS}participant/{NS}rtps")
    assert rtps is not None and rtps.find(f"{NS}participantID").text == "321"
    rtps.remove(rtps.find(f"{NS}participantID"))
    assert ET.tostring(copy) .replace(b"\n", b"").replace(b" ", b"") == \
        ET.tostring(orig).replace(b"\n", b"").replace(b" ", b"")


def test_random_ids_stay_above_a_runs_own(tmp_path):
    ids = set()
    for k in range(20):
        out = restart_profile(fastdds_profile(), tmp_path / f"r{k}.xml")
        rtps = ET.parse(out).getroot().find(f"{NS}participant/{NS}rtps")
        ids.add(int(rtps.find(f"{NS}participantID").text))
    assert all(120 <= i <= 999 for i in ids) and len(ids) > 1


def test_a_profile_without_a_participant_is_refused(tmp_path):
    bad = tmp_path / "bad.xml"
    bad.write_text("<profiles><data_writer profile_name='w'/></profiles>")
    with pytest.raises(ValueError, match="<participant> profile"):
        restart_profile(bad, tmp_path / "out.xml")
