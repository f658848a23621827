"""Scenario loading and validation (tcopc_ros.scenario): one test per bad input."""

from __future__ import annotations

import copy
import math
from importlib import resources

import numpy as np
import pytest
import yaml

from tcopc_ros.core.delay import SinusoidDelay
from tcopc_ros.core.inputs import ImpulseInput, SineSumInput
from tcopc_ros.errors import ConfigError
from tcopc_ros.scenario import BUILTIN_SCENARIOS, load_scenario, parse_q_text, parse_scenario


def builtin_raw(name: str = "paper-impulse") -> dict:
    text = resources.files("tcopc_ros").joinpath("scenarios", f"{name}.yaml").read_text("utf-8")
    return yaml.safe_load(text)


@pytest.fixture
def raw():
    return copy.deepcopy(builtin_raw())


def write(tmp_path, data, name="s.yaml"):
    path = tmp_path / name
    path.write_text(data if isinstance(data, str) else yaml.safe_dump(data), encoding="utf-8")
    return path


def expect_error(tmp_path, data, field):
    """Load through a file (the user's path) and check the error names the field."""
    with pytest.raises(ConfigError) as info:
        load_scenario(str(write(tmp_path, data)))
    err = info.value
    assert err.field == field, str(err)
    assert str(err).startswith((field + ": expected ", field + ": unknown key; expected ")), \
        str(err)
    assert "\n" not in str(err)
    return err


def expect_unknown_key(tmp_path, data, field):
    """An unknown key: the line names the field, the allowed keys and the key given."""
    err = expect_error(tmp_path, data, field)
    key = field.rsplit(".", 1)[-1]
    assert str(err).startswith(field + ": unknown key; expected one of "), str(err)
    assert str(err).endswith(f", got {key!r}"), str(err)
    return err


# --------------------------------------------------------------------- built-ins
@pytest.mark.parametrize("name", BUILTIN_SCENARIOS)
def test_builtins_load(name):
    sc = load_scenario(name)
    assert sc.name == name
    assert sc.dt == 0.001 and sc.duration == 20.0 and sc.steps == 20000 and sc.dof == 1
    assert (sc.hub.mass, sc.hub.damping, sc.hub.stiffness) == pytest.approx((0.5, 15.0, 1.0))
    assert sc.xi == pytest.approx(15.0)
    assert sc.node_names == ["node1", "node2", "node3"]
    assert [n.model.impedance for n in sc.nodes] == [
        "10*s + 5 + 400/s", "-10*s - 5 - 400/s", "-20*s - 10 - 800/s"]
    for node, a in zip(sc.nodes, (0.05, 0.10, 0.15)):
        assert isinstance(node.forward, SinusoidDelay)
        assert node.forward.delay(0.3) + node.backward.delay(0.3) == pytest.approx(
            a * 0.25 * math.sin(20 * 0.3) + a)
    np.testing.assert_allclose(sc.controller.weights, [1 / 3] * 3)
    assert sc.controller.kind == "tcopc" and sc.controller.solver == "exact"


def test_builtin_inputs():
    imp = load_scenario("paper-impulse").operator_input
    assert isinstance(imp, ImpulseInput)
    assert imp.force(0, 1e-3) == pytest.approx(1000.0) and imp.force(1, 1e-3) == 0.0
    sine = load_scenario("paper-sine").operator_input
    assert isinstance(sine, SineSumInput)
    t = 0.3
    assert sine.force(300, 1e-3) == pytest.approx(20 * (math.sin(math.pi * t)
                                                        + math.sin(0.5 * math.pi * t)))


def test_overrides_revalidate():
    sc = load_scenario("paper-sine").with_overrides(q=parse_q_text("1,1e-4,1"), solver="explicit",
                                                    duration=1.0)
    assert sc.controller.weights[1] == pytest.approx(0.9998, abs=1e-4)
    assert sc.controller.solver == "explicit" and sc.steps == 1000
    with pytest.raises(ConfigError) as info:
        load_scenario("paper-sine").with_overrides(q=[1.0, 1.0])
    assert info.value.field == "controller.q"
    with pytest.raises(ConfigError) as info:
        load_scenario("paper-sine").with_overrides(dt=-1.0)
    assert info.value.field == "dt"


def test_user_file_roundtrip(tmp_path, raw):
    raw["nodes"] = raw["nodes"][:2]
    raw["controller"]["q"] = [[2.0, 0.1], [0.1, 1.0]]
    raw["dof"] = 2
    sc = load_scenario(str(write(tmp_path, raw)))
    assert sc.node_names == ["node1", "node2"] and sc.dof == 2
    assert sc.controller.q.shape == (2, 2)


@pytest.mark.parametrize("text, values", [("1,1e-4,1", [1.0, 1e-4, 1.0]), ("2", [2.0])])
def test_parse_q_text(text, values):
    assert parse_q_text(text) == values


@pytest.mark.parametrize("text", ["1,,2", "a,b", "1,nan,1", "1,inf", ""])
def test_parse_q_text_rejects(text):
    with pytest.raises(ConfigError, match="^--q: "):
        parse_q_text(text)


# ------------------------------------------------------------ one test per error
def test_malformed_yaml(tmp_path):
    err = expect_error(tmp_path, "name: x\ndt: [0.001\nduration: 1\n", "scenario")
    assert "YAML" in str(err) and "line" in str(err)


def test_unknown_top_level_key(tmp_path, raw):
    raw["durration"] = 5.0
    expect_unknown_key(tmp_path, raw, "durration")


def test_unknown_hub_key(tmp_path, raw):
    raw["hub"]["mas"] = 1.0
    expect_unknown_key(tmp_path, raw, "hub.mas")


def test_unknown_node_key(tmp_path, raw):
    raw["nodes"][1]["impedence"] = "5"
    expect_unknown_key(tmp_path, raw, "nodes[1].impedence")


def test_unknown_controller_key(tmp_path, raw):
    raw["controller"]["gain"] = 1
    expect_unknown_key(tmp_path, raw, "controller.gain")


def test_q_wrong_size(tmp_path, raw):
    raw["controller"]["q"] = [1.0, 1.0]
    expect_error(tmp_path, raw, "controller.q")


def test_q_non_symmetric(tmp_path, raw):
    raw["controller"]["q"] = [[1.0, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    assert "symmetric" in str(expect_error(tmp_path, raw, "controller.q"))


def test_q_not_positive_definite(tmp_path, raw):
    raw["controller"]["q"] = [[1.0, 2.0, 0.0], [2.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    assert "positive-definite" in str(expect_error(tmp_path, raw, "controller.q"))


def test_q_negative_diagonal(tmp_path, raw):
    raw["controller"]["q"] = [1.0, -1e-4, 1.0]
    expect_error(tmp_path, raw, "controller.q")


def test_q_negative_weights(tmp_path, raw):
    raw["nodes"] = raw["nodes"][:2]
    raw["controller"]["q"] = [[1.0, 0.95], [0.95, 0.92]]
    expect_error(tmp_path, raw, "controller.q")


def test_impedance_unparsable(tmp_path, raw):
    raw["nodes"][2]["impedance"] = "10*s + + "
    expect_error(tmp_path, raw, "nodes[2].impedance")


def test_impedance_not_text(tmp_path, raw):
    raw["nodes"][0]["impedance"] = 5
    expect_error(tmp_path, raw, "nodes[0].impedance")


def test_impedance_unsafe(tmp_path, raw):
    raw["nodes"][0]["impedance"] = '__import__("os").system("true")'
    expect_error(tmp_path, raw, "nodes[0].impedance")


def test_impedance_too_improper(tmp_path, raw):
    raw["nodes"][1]["impedance"] = "s^2 + 10*s"
    assert "relative degree" in str(expect_error(tmp_path, raw, "nodes[1].impedance"))


def test_impedance_zero_denominator(tmp_path, raw):
    # Regression (tf_parse.py, fixed in 3f25563): '1/(s-s)' used to escape as
    # python-control's ValueError, so a user's scenario file gave a traceback
    # instead of a ConfigError naming nodes[1].impedance.
    raw["nodes"][1]["impedance"] = "1/(s-s)"
    expect_error(tmp_path, raw, "nodes[1].impedance")


def test_missing_impedance(tmp_path, raw):
    del raw["nodes"][1]["impedance"]
    expect_error(tmp_path, raw, "nodes[1].impedance")


def test_hub_model_not_msd(tmp_path, raw):
    raw["hub"]["model"] = "1/(s^2+s+1)"
    expect_error(tmp_path, raw, "hub.model")


def test_hub_model_and_parameters(tmp_path, raw):
    raw["hub"]["mass"] = 0.5
    expect_error(tmp_path, raw, "hub")


def test_hub_parameters_missing(tmp_path, raw):
    raw["hub"] = {"mass": 0.5, "damping": 15.0}
    expect_error(tmp_path, raw, "hub.stiffness")


def test_hub_parameters_invalid(tmp_path, raw):
    raw["hub"] = {"mass": -0.5, "damping": 15.0, "stiffness": 1.0}
    expect_error(tmp_path, raw, "hub.mass")


@pytest.mark.parametrize("dt", [0, 0.0, -0.001, ".001", None, True, float("nan")])
def test_dt_not_positive(tmp_path, raw, dt):
    raw["dt"] = dt
    expect_error(tmp_path, raw, "dt")


def test_dt_missing(tmp_path, raw):
    del raw["dt"]
    expect_error(tmp_path, raw, "dt")


@pytest.mark.parametrize("duration", [0, -20.0, "long", float("inf")])
def test_duration_not_positive(tmp_path, raw, duration):
    raw["duration"] = duration
    expect_error(tmp_path, raw, "duration")


def test_duration_shorter_than_a_step(tmp_path, raw):
    raw["duration"] = 0.0005
    expect_error(tmp_path, raw, "duration")


def test_unknown_scenario_name():
    with pytest.raises(ConfigError) as info:
        load_scenario("paper-impluse")
    assert info.value.field == "scenario"
    assert "paper-impulse" in str(info.value)  # says what is available


def test_missing_scenario_file(tmp_path):
    with pytest.raises(ConfigError) as info:
        load_scenario(str(tmp_path / "nope.yaml"))
    assert info.value.field == "scenario"


def test_duplicate_node_names(tmp_path, raw):
    raw["nodes"][2]["name"] = "node1"
    assert "node1" in str(expect_error(tmp_path, raw, "nodes[2].name"))


def test_node_name_not_identifier(tmp_path, raw):
    raw["nodes"][0]["name"] = "node 1"
    expect_error(tmp_path, raw, "nodes[0].name")


def test_xi_larger_than_model_index(tmp_path, raw):
    raw["hub"]["xi"] = 15.5
    err = expect_error(tmp_path, raw, "hub.xi")
    assert "15" in str(err)


def test_xi_smaller_than_model_index_is_fine(tmp_path, raw):
    raw["hub"]["xi"] = 10.0
    assert load_scenario(str(write(tmp_path, raw))).xi == 10.0


@pytest.mark.parametrize("xi", [-1.0, "big", float("nan")])
def test_xi_invalid(tmp_path, raw, xi):
    raw["hub"]["xi"] = xi
    expect_error(tmp_path, raw, "hub.xi")


def test_unknown_controller(tmp_path, raw):
    raw["controller"]["kind"] = "pid"
    expect_error(tmp_path, raw, "controller.kind")


def test_unknown_solver(tmp_path, raw):
    raw["controller"]["solver"] = "rk4"
    expect_error(tmp_path, raw, "controller.solver")


def test_alpha_max_invalid(tmp_path, raw):
    raw["controller"]["alpha_max"] = [1.0, 2.0]
    expect_error(tmp_path, raw, "controller.alpha_max")


def test_nodes_empty(tmp_path, raw):
    raw["nodes"] = []
    expect_error(tmp_path, raw, "nodes")


def test_dof_invalid(tmp_path, raw):
    raw["dof"] = 0
    expect_error(tmp_path, raw, "dof")


def test_delay_invalid(tmp_path, raw):
    raw["nodes"][1]["delay"] = {"type": "sinusoid", "a": -0.1}
    expect_error(tmp_path, raw, "nodes[1].delay.a")


def test_delay_trace_relative_to_scenario_file(tmp_path, raw):
    (tmp_path / "d.csv").write_text("time,delay\n0,0.02\n1,0.04\n", encoding="utf-8")
    raw["nodes"][0]["delay"] = {"type": "trace", "file": "d.csv"}
    sc = load_scenario(str(write(tmp_path, raw)))
    assert sc.nodes[0].forward.delay(0.5) == pytest.approx(0.015)
    (tmp_path / "bad.csv").write_text("0,0.02\n1,x\n", encoding="utf-8")
    raw["nodes"][0]["delay"] = {"type": "trace", "file": "bad.csv"}
    expect_error(tmp_path, raw, "nodes[0].delay.file")


def test_follower_bandwidth_invalid(tmp_path, raw):
    raw["nodes"][0]["follower_bandwidth"] = 0
    expect_error(tmp_path, raw, "nodes[0].follower_bandwidth")


def test_input_invalid(tmp_path, raw):
    raw["input"] = {"type": "step"}
    expect_error(tmp_path, raw, "input.type")
    raw["input"] = {"type": "impulse", "magnitude": "one"}
    expect_error(tmp_path, raw, "input.magnitude")


def test_divergence_invalid(tmp_path, raw):
    raw["divergence"] = {"speed_limit": -1}
    expect_error(tmp_path, raw, "divergence.speed_limit")


def test_parse_scenario_direct(raw):
    raw["controller"]["q"] = [1, 1e4, 1]
    sc = parse_scenario(raw)
    assert sc.controller.weights[1] == pytest.approx(5e-5, rel=1e-3)


@pytest.mark.parametrize("text", ["", "- 1\n- 2\n", "just a string\n"])
def test_top_level_not_a_mapping_names_a_field(tmp_path, text):
    # Regression, fixed in 39b29d4 (scenario.py, parse_scenario →
    # _check_keys(raw, _TOP_KEYS, "")): an empty
    # file or a YAML list/string gave ConfigError with field "" and the message
    # ": expected a mapping, got None", naming no field.
    with pytest.raises(ConfigError) as info:
        load_scenario(str(write(tmp_path, text)))
    assert info.value.field != ""
    assert not str(info.value).startswith(":")


# ------------------------------------------------------------------ faults in a scenario
def test_scenario_faults_reach_the_relay_parameters(tmp_path, raw):
    from tcopc_ros.core.faults import stream_faults_from_params
    from tcopc_ros.wire.node_params import scenario_to_params

    raw["fault_seed"] = 7
    raw["nodes"][1]["faults"] = {"backward": {"loss": 0.3},
                                 "forward": {"silence": [{"start": 1.0, "end": 1.5}]}}
    sc = load_scenario(str(write(tmp_path, raw)))
    assert sc.fault_seed == 7
    assert sc.nodes[1].faults["backward"].active and not sc.nodes[0].faults["backward"].active
    relay = scenario_to_params(sc)["delay_relay"]
    assert relay["fault"]["seed"] == 7
    assert set(relay["fault"]) == {"seed", "node2"}        # links without faults stay default
    for direction, cfg in sc.nodes[1].faults.items():       # the relay reads back the same
        back = stream_faults_from_params(relay["fault"]["node2"][direction], "p")
        assert back == cfg


def test_scenario_without_faults_writes_no_fault_parameters(raw, tmp_path):
    from tcopc_ros.wire.node_params import scenario_to_params

    assert "fault" not in scenario_to_params(load_scenario(str(write(tmp_path, raw))))[
        "delay_relay"]


@pytest.mark.parametrize("faults, field", [
    ({"sideways": {}}, "nodes[0].faults"),
    ({"backward": {"loss": 1.5}}, "nodes[0].faults.backward.loss"),
    ({"backward": {"drop": 0.1}}, "nodes[0].faults.backward"),
])
def test_scenario_fault_errors_name_the_field(tmp_path, raw, faults, field):
    raw["nodes"][0]["faults"] = faults
    with pytest.raises(ConfigError) as info:
        load_scenario(str(write(tmp_path, raw)))
    text = str(info.value)
    assert info.value.field.startswith(field) and "expected" in text and "\n" not in text, text


@pytest.mark.parametrize("seed", [-1, 1.5, True, 2**31])
def test_scenario_fault_seed_is_validated(tmp_path, raw, seed):
    raw["fault_seed"] = seed
    expect_error(tmp_path, raw, "fault_seed")
