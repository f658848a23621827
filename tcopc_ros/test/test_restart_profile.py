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


# ------------------------------------------------- reception threads at real-time priority
def _rx(path):
    """(scheduling_policy, priority) of every transport's reception threads and of the
    participant's timed-events and builtin-sender threads in a profile."""
    root = ET.parse(path).getroot()
    blocks = [t.find(f"{NS}default_reception_threads")
              for t in root.iter(f"{NS}transport_descriptor")]
    rtps = root.find(f"{NS}participant/{NS}rtps")
    blocks += [rtps.find(f"{NS}{name}") for name in ("timed_events_thread",
                                                       "builtin_controllers_sender_thread")]
    return [None if b is None else (int(b.findtext(f"{NS}scheduling_policy")),
                                    int(b.findtext(f"{NS}priority"))) for b in blocks]


@pytest.mark.parametrize("name", ["fastdds_localhost_udp.xml", "fastdds_tcopc.xml",
                                  "fastdds_tcopc_fast_fail.xml", "fastdds_udp.xml"])
def test_every_transport_receives_at_fifo_below_the_loops(name, monkeypatch):
    """A CPU burner starved normal-priority reception threads until the relay's UDP socket
    overflowed, and slowed the discovery of restarted processes (issue 18): the profiles give
    the reception, timed-event and builtin-sender threads SCHED_FIFO 8, below every loop of
    the default --rt-priority 10 (recorder 9), and other priorities get a rewritten copy."""
    from tcopc_ros.ros import runner

    monkeypatch.setattr(runner, "realtime_permitted", lambda: True)
    base = fastdds_profile(name)
    assert len(_rx(base)) >= 3 and set(_rx(base)) == {(1, runner.PROFILE_RX_PRIORITY)}
    assert runner.rx_priority_for(runner.DEFAULT_RT_PRIORITY) == runner.PROFILE_RX_PRIORITY
    assert runner.PROFILE_RX_PRIORITY < min(runner.rt_priority_for(n, 10) for n in
                                            ("hub", "delay_relay", "node1", "recorder"))
    for rt, want in ((5, (1, 3)), (2, (1, 1)), (0, None)):
        copy = fastdds_profile(name, rt)
        assert copy != base and set(_rx(copy)) == {want}, (rt, _rx(copy))
        # the rest of the profile is the package's
        strip = [ET.tostring(t.find(f"{NS}type")) for t in
                 ET.parse(copy).getroot().iter(f"{NS}transport_descriptor")]
        assert strip == [ET.tostring(t.find(f"{NS}type")) for t in
                         ET.parse(base).getroot().iter(f"{NS}transport_descriptor")]
    monkeypatch.setattr(runner, "realtime_permitted", lambda: False)
    assert set(_rx(fastdds_profile(name))) == {None}   # not permitted: no error per thread


def test_a_package_profile_in_the_environment_follows_the_rt_priority(monkeypatch):
    """The test harness points Fast DDS at the package's profile (real-time DDS threads); a
    run with --rt-priority 0 (the fault tests) must not get real-time DDS threads above its
    normal-priority loops: the runners swap in the copy for their priority. A profile of the
    user's own is left alone."""
    from tcopc_ros.ros import runner

    monkeypatch.setattr(runner, "realtime_permitted", lambda: True)
    base = str(fastdds_profile())
    monkeypatch.setenv("FASTRTPS_DEFAULT_PROFILES_FILE", base)
    monkeypatch.setenv("FASTDDS_DEFAULT_PROFILES_FILE", base)
    assert runner.ros_env(5)["FASTRTPS_DEFAULT_PROFILES_FILE"] == base
    env = runner.ros_env(5, rt_priority=0)
    assert env["FASTRTPS_DEFAULT_PROFILES_FILE"] == env["FASTDDS_DEFAULT_PROFILES_FILE"] == \
        str(fastdds_profile(rt_priority=0)) != base
    assert set(_rx(env["FASTRTPS_DEFAULT_PROFILES_FILE"])) == {None}
    monkeypatch.setenv("FASTRTPS_DEFAULT_PROFILES_FILE", env["FASTRTPS_DEFAULT_PROFILES_FILE"])
    assert runner.ros_env(5)["FASTRTPS_DEFAULT_PROFILES_FILE"] == base    # and back
    monkeypatch.setenv("FASTRTPS_DEFAULT_PROFILES_FILE", "/somewhere/mine.xml")
    assert runner.ros_env(5, rt_priority=0)["FASTRTPS_DEFAULT_PROFILES_FILE"] == \
        "/somewhere/mine.xml"
