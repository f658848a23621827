"""Security defaults (docs/security.md): loopback discovery, safe parsing, confined outputs.

* No ``shell=True``, ``eval``/``exec``, ``pickle``/``marshal``/``shelve``, ``os.system``,
  ``yaml.load`` without a safe loader, ``allow_pickle=True`` in the package or the scripts
  (:data:`ALLOWED` lists every deliberate exception: one, the scenario loader).
* Discovery stays on loopback: the runners force ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``
  and drop ``ROS_LOCALHOST_ONLY`` whatever the caller's environment says.
* YAML (scenarios, parameter files, ``--set`` values) is read with the safe loader: a
  ``!!python/...`` tag is refused, never constructed. Bags are read by rosbags, which loads
  ``metadata.yaml`` safely and deserializes messages as data.
* Outputs stay inside the folder the user named: ``tcopc_sim`` and the runners' parameter
  writer create files only under ``--out``; a node name that could escape (``../evil``,
  ``a/b``) is refused by validation; path parameters overridden with ``--set`` must stay
  inside ``--out``; reading a trace file outside the scenario's folder is fine.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest
import yaml

from tcopc_ros.errors import ConfigError

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = ROOT / "tcopc_ros" / "tcopc_ros"
SCRIPTS = ROOT / "scripts"

#: Patterns that must not appear in code (comments and docstrings included: keep it simple).
FORBIDDEN = {
    "shell=True": re.compile(r"shell\s*=\s*True"),
    "eval(": re.compile(r"(?<![\w.])eval\s*\("),
    "exec(": re.compile(r"(?<![\w.])exec\s*\("),
    "pickle": re.compile(r"\b(c?pickle|marshal|shelve|dill)\b"),
    "os.system / os.popen": re.compile(r"\bos\.(system|popen)\s*\("),
    "yaml.load( without SafeLoader": re.compile(
        r"yaml\.(load|load_all)\s*\((?![^)]*Loader\s*=\s*yaml\.C?SafeLoader)"),
    "unsafe yaml loaders": re.compile(r"\b(unsafe_load|full_load|UnsafeLoader|FullLoader)\b"),
    "allow_pickle=True": re.compile(r"allow_pickle\s*=\s*True"),
    "__import__(": re.compile(r"__import__\s*\("),
}
#: Deliberate exceptions: {(relative path, pattern name): why}.
ALLOWED: dict[tuple[str, str], str] = {
    ("tcopc_ros/tcopc_ros/scenario.py", "yaml.load( without SafeLoader"):
        "yaml_safe_load: the one yaml.load, with YamlLoader (a yaml.SafeLoader subclass that "
        "adds YAML 1.2's float rule); the tag tests below load through it",
}
#: In shell scripts: no eval, and no unquoted expansion handed to a shell.
SHELL_FORBIDDEN = {
    "eval": re.compile(r"(^|[;&|]\s*|\s)eval\s"),
    "bash -c / sh -c": re.compile(r"\b(ba)?sh\s+-c\b"),
}


def _sources() -> list[Path]:
    files = sorted(PACKAGE.rglob("*.py"))
    files += sorted(p for p in SCRIPTS.iterdir() if p.is_file())
    return files


def _code(path: Path) -> str:
    return path.read_text(encoding="utf-8", errors="replace")


@pytest.mark.parametrize("name", sorted(FORBIDDEN))
def test_no_dangerous_calls_in_package_and_scripts(name):
    pattern = FORBIDDEN[name]
    hits = []
    for path in _sources():
        rel = str(path.relative_to(ROOT))
        if (rel, name) in ALLOWED:
            continue
        for lineno, line in enumerate(_code(path).splitlines(), start=1):
            if pattern.search(line):
                hits.append(f"{rel}:{lineno}: {line.strip()}")
    assert not hits, "\n".join(hits)


def test_shell_scripts_do_not_eval():
    hits = []
    for path in SCRIPTS.iterdir():
        text = _code(path)
        if not (path.suffix == ".sh" or text.startswith("#!/usr/bin/env bash")):
            continue
        for lineno, line in enumerate(text.splitlines(), start=1):
            code = line.split("#", 1)[0] if not line.lstrip().startswith("#") else ""
            for name, pattern in SHELL_FORBIDDEN.items():
                if pattern.search(code):
                    hits.append(f"{path.name}:{lineno}: {name}: {line.strip()}")
    assert not hits, "\n".join(hits)


def test_subprocess_calls_pass_argument_lists():
    """Every subprocess call in the package/scripts passes a list (no command strings)."""
    call = re.compile(r"subprocess\.(run|Popen|call|check_call|check_output)\(\s*([\"'f])")
    hits = [f"{p.relative_to(ROOT)}: {m.group(0)}" for p in _sources()
            for m in call.finditer(_code(p))]
    assert not hits, hits


# ---------------------------------------------------------------------------- discovery
def test_runners_force_loopback_discovery(monkeypatch):
    from tcopc_ros.ros.runner import ros_env

    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "SUBNET")
    monkeypatch.setenv("ROS_LOCALHOST_ONLY", "0")
    env = ros_env(105)
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert "ROS_LOCALHOST_ONLY" not in env
    assert env["ROS_DOMAIN_ID"] == "105"


@pytest.mark.parametrize("script", ["run_network.sh", "env.sh"])
def test_shell_scripts_set_loopback_discovery(script):
    text = _code(SCRIPTS / script)
    assert "export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST" in text
    assert "unset ROS_LOCALHOST_ONLY" in text
    assert "ROS_DOMAIN_ID" in text


def test_fastdds_profile_keeps_udp_on_loopback():
    text = _code(ROOT / "tcopc_ros" / "config" / "fastdds_tcopc.xml")
    assert "<address>127.0.0.1</address>" in text
    assert "<useBuiltinTransports>false</useBuiltinTransports>" in text


def test_default_one_host_profile_is_udp_on_loopback_only(monkeypatch):
    """The default (``--transport udp``): one UDP transport whitelisted to 127.0.0.1, no
    shared memory, and every locator a participant announces on 127.0.0.1 — so the
    shared-memory transport rmw_fastrtps adds in LOCALHOST mode is never used."""
    import xml.etree.ElementTree as ET

    from tcopc_ros.ros.runner import TRANSPORT_PROFILES, fastdds_profile, ros_env

    ns = "{http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles}"
    path = fastdds_profile()
    assert path is not None and path.name == TRANSPORT_PROFILES["udp"]
    root = ET.parse(path).getroot()
    kinds = [t.findtext(f"{ns}type") for t in root.iter(f"{ns}transport_descriptor")]
    assert kinds == ["UDPv4"]
    white = [a.text for a in root.iter(f"{ns}interfaceWhiteList") for a in a]
    assert white == ["127.0.0.1"]
    rtps = root.find(f"{ns}participant/{ns}rtps")
    assert rtps.findtext(f"{ns}useBuiltinTransports") == "false"
    for lists in ("defaultUnicastLocatorList", f"builtin/{ns}metatrafficUnicastLocatorList"):
        addrs = [a.text for a in rtps.find(f"{ns}{lists}").iter(f"{ns}address")]
        assert addrs == ["127.0.0.1"], lists
    monkeypatch.delenv("FASTRTPS_DEFAULT_PROFILES_FILE", raising=False)
    monkeypatch.delenv("FASTDDS_DEFAULT_PROFILES_FILE", raising=False)
    monkeypatch.delenv("TCOPC_FASTDDS_PROFILE", raising=False)
    assert ros_env(5)["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(path)
    assert ros_env(5, "shm")["FASTDDS_DEFAULT_PROFILES_FILE"] == \
        str(fastdds_profile("fastdds_tcopc.xml"))


# ------------------------------------------------------------------------- safe parsing
PYTHON_TAG = "!!python/object/apply:os.system ['echo pwned > {marker}']\n"


def test_scenario_yaml_tags_are_refused_not_executed(tmp_path):
    from tcopc_ros.scenario import load_scenario

    marker = tmp_path / "pwned"
    path = tmp_path / "evil.yaml"
    path.write_text("dt: " + PYTHON_TAG.format(marker=marker), encoding="utf-8")
    with pytest.raises(ConfigError, match="^scenario: expected well-formed YAML"):
        load_scenario(path)
    assert not marker.exists()


def test_set_values_and_parameter_files_are_read_safely(tmp_path):
    from tcopc_ros.ros.lifecycle import check_ros_args
    from tcopc_ros.ros.params import parse_param_overrides

    marker = tmp_path / "pwned"
    with pytest.raises(ConfigError, match="^--set hub.rate: expected"):
        parse_param_overrides(["hub.rate=" + PYTHON_TAG.format(marker=marker).strip()])
    params = tmp_path / "p.yaml"
    params.write_text("/**/hub:\n  ros__parameters:\n    rate: "
                      + PYTHON_TAG.format(marker=marker), encoding="utf-8")
    with pytest.raises(ConfigError, match="^--params-file: expected"):
        check_ros_args(["x", "--ros-args", "--params-file", str(params)])
    assert not marker.exists()


def test_transfer_function_text_is_never_executed(tmp_path):
    from tcopc_ros.core.tf_parse import parse_tf

    marker = tmp_path / "pwned"
    for text in (f"__import__('os').system('touch {marker}')", "s.__class__", "(lambda: s)()",
                 "[s for s in ()]", "s if 1 else s", "open('x')", "s @ s"):
        with pytest.raises(ConfigError):
            parse_tf(text, "z")
    assert not marker.exists()


def test_bags_from_elsewhere_are_parsed_as_data(tmp_path):
    """A bag whose metadata.yaml carries a python tag: refused by rosbags, nothing runs."""
    from rosbags.rosbag2 import Reader

    marker = tmp_path / "pwned"
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "metadata.yaml").write_text(
        "rosbag2_bagfile_information: " + PYTHON_TAG.format(marker=marker), encoding="utf-8")
    with pytest.raises(Exception) as info:  # rosbags' ReaderError
        Reader(bag).open()
    assert "python" in str(info.value).lower() or "yaml" in str(info.value).lower()
    assert not marker.exists()


def test_bag_readers_use_only_rosbags_and_json():
    for path in [*sorted((PACKAGE / "wire" / "bag").glob("*.py")),
                 *sorted((PACKAGE / "analysis").glob("*.py"))]:
        if not path.exists():
            continue
        text = _code(path)
        assert "yaml.load(" not in text and "pickle" not in text, path


# ----------------------------------------------------------------- output confinement
def _snapshot(folder: Path) -> set[Path]:
    return {p for p in folder.rglob("*")}


def test_sim_writes_only_inside_out_and_reads_traces_from_outside(tmp_path):
    """``../trace.csv`` (outside the scenario's folder) is read; outputs stay in --out."""
    from tcopc_ros.cli.sim import main

    (tmp_path / "trace.csv").write_text("time,force\n0,0\n0.01,5\n0.02,0\n", encoding="utf-8")
    scen_dir = tmp_path / "scenarios"
    scen_dir.mkdir()
    builtin = (PACKAGE / "scenarios" / "paper-impulse.yaml").read_text(encoding="utf-8")
    text = builtin.replace("  type: impulse\n  magnitude: 1.0   # N*s\n  time: 0.0        # s\n",
                           "  type: trace\n  file: ../trace.csv\n")
    assert "trace.csv" in text
    (scen_dir / "trace.yaml").write_text(text, encoding="utf-8")
    before = _snapshot(tmp_path)
    out = tmp_path / "out"
    assert main(["--scenario", str(scen_dir / "trace.yaml"), "--duration", "0.05",
                 "--out", str(out)]) == 0
    created = _snapshot(tmp_path) - before
    assert created and all(p == out or out in p.parents for p in created), created
    assert (out / "summary.json").is_file()


def test_network_run_folder_and_every_output_path_inside_out(tmp_path):
    from tcopc_ros.ros.params import prepare_run, prepare_scenario
    from tcopc_ros.wire.node_params import OUTPUT_PATH_PARAMETERS

    out = tmp_path / "run"
    before = _snapshot(tmp_path)
    paths = prepare_run(out, prepare_scenario("paper-impulse"))
    created = _snapshot(tmp_path) - before
    assert all(p == out or out in p.parents for p in created), created
    root = out.resolve()
    for node, path in paths.items():
        values = next(iter(yaml.safe_load(path.read_text()).values()))["ros__parameters"]
        for key in OUTPUT_PATH_PARAMETERS:
            if values.get(key):
                target = Path(values[key]).resolve()
                assert root in target.parents, (node, key, target)


@pytest.mark.parametrize("override", ["recorder.bag_path=/tmp/elsewhere",
                                      "hub.summary_file=../x.json",
                                      "node1.summary_file=/etc/tcopc.json",
                                      "delay_relay.summary_file=run/../../x.json"])
def test_set_cannot_send_outputs_outside_out(tmp_path, override):
    from tcopc_ros.ros.params import parse_param_overrides, prepare_run, prepare_scenario

    out = tmp_path / "run"
    with pytest.raises(ConfigError, match=r"^--set \w+\.\w+: expected a path inside --out"):
        prepare_run(out, prepare_scenario("paper-impulse"),
                    overrides=parse_param_overrides([override]))
    assert not out.exists()


@pytest.mark.parametrize("name", ["../evil", "a/b", "", "1abc", "ñandu", "hub", "recorder",
                                  "a b", "x" * 64, "with.dot", "~home"])
def test_node_names_that_could_escape_are_refused(name):
    from tcopc_ros.scenario import validate_node_names

    with pytest.raises(ConfigError, match="^nodes: expected"):
        validate_node_names([name], "nodes")


def test_node_name_rule_accepts_ros_names():
    from tcopc_ros.scenario import validate_node_names

    assert validate_node_names(["node1", "Wall_2", "x" * 63], "nodes") == ["node1", "Wall_2",
                                                                         "x" * 63]


def test_conftest_keeps_tests_on_loopback():
    assert os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE") == "LOCALHOST"
    assert "ROS_LOCALHOST_ONLY" not in os.environ
