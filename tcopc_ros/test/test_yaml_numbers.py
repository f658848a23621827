"""Numbers in exponent form without a dot (``1e-3``) are numbers wherever YAML is read.

PyYAML implements YAML 1.1, where ``1e-3`` is a string (its float pattern needs a dot);
YAML 1.2 reads it as a float. Scenario files, ``--set`` values and everything else read
through :func:`tcopc_ros.scenario.load_yaml_text` follow YAML 1.2 here (issue 12, item 4).
"""

from __future__ import annotations

import math

import pytest

from tcopc_ros.errors import ConfigError
from tcopc_ros.scenario import load_scenario, load_yaml_file, load_yaml_text
from tcopc_ros.wire.node_params import build_params, parse_param_overrides

SCENARIO = """\
name: exponents
dt: 1e-3
duration: 5e-2
hub: {{mass: 5e-1, damping: 1.5e1, stiffness: 1}}
input: {{type: impulse, magnitude: {magnitude}}}
controller: {{q: [1, 1e-4]}}
nodes:
  - {{impedance: "10*s + 5 + 400/s", delay: {{type: constant, round_trip: 2e-2}}}}
  - {{impedance: "-10*s - 5 - 400/s", follower_bandwidth: 3E1}}
"""


@pytest.mark.parametrize("text, value", [
    ("1e-9", 1e-9), ("1E-9", 1e-9), ("-2e+3", -2000.0), ("+5e0", 5.0), ("1e9", 1e9),
    ("1.0e-9", 1e-9), ("1.5e9", 1.5e9), (".5e1", 5.0), ("3.", 3.0), ("0.001", 0.001),
])
def test_exponent_forms_are_floats(text, value):
    got = load_yaml_text(f"x: {text}", "test")["x"]
    assert isinstance(got, float) and got == value


@pytest.mark.parametrize("text, value", [
    ("12", 12), ("0x1f", 31), ("true", True), ("1e", "1e"), ("e5", "e5"), ("1e-9x", "1e-9x"),
    ("'1e-9'", "1e-9"), ("1_000", 1000), ("1.5.3", "1.5.3"),
])
def test_other_scalars_unchanged(text, value):
    got = load_yaml_text(f"x: {text}", "test")["x"]
    assert got == value and type(got) is type(value)


def test_loader_does_not_change_pyyaml_globally():
    import yaml

    load_yaml_text("x: 1e-3", "test")
    assert yaml.safe_load("x: 1e-3") == {"x": "1e-3"}   # other users of PyYAML keep YAML 1.1


def test_scenario_numbers_in_exponent_form(tmp_path):
    path = tmp_path / "exp.yaml"
    path.write_text(SCENARIO.format(magnitude="2e0"), encoding="utf-8")
    sc = load_scenario(path)
    assert sc.dt == 1e-3 and sc.duration == 0.05 and sc.steps == 50
    assert sc.hub.mass == 0.5 and sc.hub.damping == 15.0
    assert sc.operator_input.magnitude == 2.0
    assert sc.controller.q.diagonal().tolist() == [1.0, 1e-4]
    assert sc.nodes[0].forward.delay(0.0) == pytest.approx(0.01)
    assert sc.nodes[1].model.follower_bandwidth == 30.0


def test_dt_1e_minus_9_is_a_number(tmp_path):
    """The issue's case: ``dt: 1e-9`` was refused as the text '1e-9'."""
    path = tmp_path / "tiny.yaml"
    path.write_text(SCENARIO.format(magnitude=1).replace("dt: 1e-3", "dt: 1e-9")
                    .replace("duration: 5e-2", "duration: 1e-8"), encoding="utf-8")
    sc = load_scenario(path)
    assert sc.dt == 1e-9 and sc.steps == 10
    path.write_text(SCENARIO.format(magnitude=1).replace("dt: 1e-3", "dt: 2e0"),
                    encoding="utf-8")
    with pytest.raises(ConfigError) as err:      # out of range: the error shows a number
        load_scenario(path)
    assert str(err.value) == "dt: expected a number > 0 and <= 1 s, got 2.0"


def test_set_values_in_exponent_form():
    sc = load_scenario("paper-impulse")
    over = parse_param_overrides(["hub.force_limit=1e3", "hub.q=[1, 1e-4, 1]",
                                  "delay_relay.delay.node1.round_trip=5e-2"])
    assert over["hub"]["force_limit"] == 1000.0
    params = build_params(sc, overrides=over)
    assert params["hub"]["force_limit"] == 1000.0
    assert params["hub"]["q"] == [1.0, 1e-4, 1.0]
    assert params["delay_relay"]["delay"]["node1"]["round_trip"] == 0.05


def test_yaml_file_reader_is_reusable(tmp_path):
    """Another reader (e.g. a study file) gets the same numbers and one-line errors."""
    good = tmp_path / "study.yaml"
    good.write_text("runs: 3\nrate: 5e2\n", encoding="utf-8")
    assert load_yaml_file(good, "study") == {"runs": 3, "rate": 500.0}
    bad = tmp_path / "bad.yaml"
    bad.write_text("runs: [1, 2\n", encoding="utf-8")
    with pytest.raises(ConfigError) as err:
        load_yaml_file(bad, "study")
    assert err.value.field == "study" and "malformed YAML" in str(err.value)
    with pytest.raises(ConfigError) as err:
        load_yaml_file(tmp_path / "missing.yaml", "study")
    assert err.value.field == "study" and "No such file" in str(err.value)
    big = tmp_path / "big.yaml"
    big.write_text("x: 1\n" * 10, encoding="utf-8")
    with pytest.raises(ConfigError) as err:
        load_yaml_file(big, "study", max_bytes=10)
    assert "at most 10 bytes" in str(err.value)
    assert math.isinf(load_yaml_text("x: .inf", "t")["x"])


def test_the_loader_is_a_safe_loader(tmp_path):
    """YamlLoader only adds a float rule to yaml.SafeLoader: tags are still refused."""
    import yaml

    from tcopc_ros.scenario import YamlLoader, yaml_safe_load

    assert issubclass(YamlLoader, yaml.SafeLoader)
    marker = tmp_path / "pwned"
    with pytest.raises(yaml.YAMLError):
        yaml_safe_load(f"x: !!python/object/apply:os.system ['touch {marker}']")
    assert not marker.exists()
