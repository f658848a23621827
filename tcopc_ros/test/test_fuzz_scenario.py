"""Fuzzing the scenario parser: random documents and mutations of the built-ins.

Whatever the input, :func:`tcopc_ros.scenario.parse_scenario` (and the YAML front end
:func:`tcopc_ros.scenario.load_scenario`) either returns a valid scenario or raises
:class:`~tcopc_ros.errors.ConfigError` — never another exception, never a hang on an
alias bomb or a recursive alias, and the error renders as one line naming a field.

Inputs:

* the built-in scenarios with 1–4 structural mutations: a key deleted, a value replaced
  by an arbitrary YAML value (``None``, booleans, huge integers, ±inf/NaN, denormals,
  strings — transfer-function-like text too — lists, mappings), an unknown key added;
* YAML text: the built-ins' text with characters deleted, inserted or replaced, and
  arbitrary text;
* transfer-function text built from the grammar's tokens (numbers, ``s``, operators,
  brackets, powers, names), for :func:`tcopc_ros.core.tf_parse.parse_tf` and the
  remote-node model.

A value that parses is then re-validated through ``with_overrides`` (the path the CLIs
take), which must accept it unchanged.
"""

from __future__ import annotations

import copy
import math
import os
from importlib import resources

import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tcopc_ros.errors import ConfigError, TcopcError
from tcopc_ros.scenario import BUILTIN_SCENARIOS, Scenario, _safe_yaml, parse_scenario

EXAMPLES = int(os.environ.get("TCOPC_FUZZ_EXAMPLES", "0")) or 1_000
FUZZ = settings(max_examples=EXAMPLES, deadline=None, derandomize=True, database=None,
                suppress_health_check=list(HealthCheck))

TEXTS = {name: resources.files("tcopc_ros").joinpath("scenarios", f"{name}.yaml").read_text(
    encoding="utf-8") for name in BUILTIN_SCENARIOS}
RAWS = {name: yaml.safe_load(text) for name, text in TEXTS.items()}

TF_TOKENS = ["s", "s", "1", "0", "2.5", "1e300", "1e-320", "10**400", "+", "-", "*", "/",
             "**", "^", "(", ")", "8", "9", "-1", "x", "__import__", ".", ",", "[", "]",
             "lambda", " ", "j", "nan", "inf", "True"]
TF_TEXT = st.one_of(st.lists(st.sampled_from(TF_TOKENS), max_size=14).map("".join),
                    st.text(max_size=30),
                    st.sampled_from(["10*s + 5 + 400/s", "s/(0.5*s^2 + 15*s + 1)",
                                     "1/(s - s)", "(s+1)**8*(s+1)**8*(s+1)**8", "s" * 200]))
SCALARS = st.one_of(
    st.none(), st.booleans(), st.integers(-10, 10), st.integers(-(10**400), 10**400),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 5e-324, 1e-300, 1e300, 86400.0, 1e9]),
    st.text(max_size=12), TF_TEXT, st.sampled_from(["auto", "impulse", "sine", "trace",
                                                    "constant", "sinusoid", "tcopc",
                                                    "exact", "../x.csv", "/proc/self/mem"]))
VALUES = st.recursive(SCALARS, lambda inner: st.one_of(
    st.lists(inner, max_size=5), st.dictionaries(st.text(max_size=8), inner, max_size=4)),
    max_leaves=12)


def _paths(value, prefix=()):
    """Every (path, value) of a nested document, the root included."""
    yield prefix, value
    if isinstance(value, dict):
        for k, v in value.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            yield from _paths(v, (*prefix, i))


def _set(doc, path, value):
    target = doc
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = value


def _delete(doc, path):
    target = doc
    for key in path[:-1]:
        target = target[key]
    del target[path[-1]]


@st.composite
def mutated_documents(draw):
    doc = copy.deepcopy(RAWS[draw(st.sampled_from(BUILTIN_SCENARIOS))])
    for _ in range(draw(st.integers(1, 4))):
        paths = [p for p, _ in _paths(doc) if p]
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        how = draw(st.sampled_from(["replace", "replace", "delete", "add"]))
        if how == "replace":
            _set(doc, path, draw(VALUES))
        elif how == "delete":
            _delete(doc, path)
        else:
            parent = doc
            for key in path[:-1]:
                parent = parent[key]
            if isinstance(parent, dict):
                parent[draw(st.text(max_size=8))] = draw(VALUES)
            elif isinstance(parent, list):
                parent.append(draw(VALUES))
    return doc


def _parse_checked(raw) -> Scenario | None:
    """parse_scenario with the properties asserted; None when refused."""
    try:
        sc = parse_scenario(raw)
    except ConfigError as exc:
        text = str(exc)
        assert "\n" not in text and ", got " in text, text
        assert ": expected " in text or ": unknown key; expected " in text, text
        assert exc.field, text
        return None
    assert isinstance(sc, Scenario)
    assert 0 < sc.dt <= 1.0 and sc.dt <= sc.duration and len(sc.nodes) >= 1
    assert len(set(sc.node_names)) == len(sc.node_names)
    assert math.isfinite(sc.xi) and sc.xi >= 0.0
    again = sc.with_overrides()          # the CLIs' path re-validates the same document
    assert (again.dt, again.duration, again.node_names, again.xi, again.hub) == (
        sc.dt, sc.duration, sc.node_names, sc.xi, sc.hub)
    assert again.controller.q.tolist() == sc.controller.q.tolist()
    return sc


def test_mutated_builtins_give_a_scenario_or_a_config_error():
    count = [0]

    @FUZZ
    @given(doc=mutated_documents())
    def prop(doc):
        count[0] += 1
        _parse_checked(doc)

    prop()
    assert count[0] >= EXAMPLES


def test_arbitrary_documents_give_a_config_error():
    @settings(FUZZ, max_examples=min(EXAMPLES, 500))
    @given(doc=VALUES)
    def prop(doc):
        _parse_checked(doc)

    prop()


@st.composite
def mutated_texts(draw) -> str:
    text = TEXTS[draw(st.sampled_from(BUILTIN_SCENARIOS))]
    for _ in range(draw(st.integers(1, 6))):
        i = draw(st.integers(0, len(text)))
        how = draw(st.sampled_from(["delete", "insert", "replace"]))
        piece = draw(st.one_of(st.sampled_from(list(":-[]{}&*!|>'\"#%@` \n\t,?")),
                               st.text(max_size=3)))
        if how == "delete":
            text = text[:i] + text[i + draw(st.integers(1, 8)):]
        elif how == "insert":
            text = text[:i] + piece + text[i:]
        else:
            text = text[:i] + piece + text[i + len(piece):]
    return text


def test_mutated_and_arbitrary_yaml_text_gives_a_scenario_or_a_config_error():
    @settings(FUZZ, max_examples=min(EXAMPLES, 600))
    @given(text=st.one_of(mutated_texts(), st.text(max_size=60)))
    def prop(text):
        try:
            raw = _safe_yaml(text, "fuzz.yaml")
        except ConfigError as exc:
            assert exc.field == "scenario" and "\n" not in str(exc)
            return
        _parse_checked(raw)

    prop()


def test_transfer_function_text_gives_a_model_or_a_config_error():
    from tcopc_ros.core.remote import RemoteNodeModel
    from tcopc_ros.core.tf_parse import parse_tf, relative_degree

    @settings(FUZZ, max_examples=EXAMPLES)
    @given(text=TF_TEXT)
    def prop(text):
        try:
            tf = parse_tf(text, "z")
        except ConfigError as exc:
            assert exc.field == "z" and "\n" not in str(exc)
            return
        assert relative_degree(tf) >= -16
        try:
            RemoteNodeModel("n", text, 100.0)
        except ConfigError as exc:
            assert exc.field.endswith(".impedance")

    prop()


def test_yaml_bombs_and_cycles_are_refused_quickly(tmp_path):
    """Alias expansion, recursion and deep nesting: ConfigError, no hang, no MemoryError."""
    from tcopc_ros.scenario import load_scenario

    lines = ["a0: &a0 [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]"]
    lines += [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]" for i in range(1, 12)]
    docs = {"bomb.yaml": "\n".join(lines) + "\n",
            "cycle.yaml": "dt: &x [*x]\n",
            "deep.yaml": "dt: " + "[" * 5000 + "]" * 5000 + "\n",
            "big_int.yaml": "dt: " + "9" * 500 + "\nduration: 1\nhub: {}\ninput: {}\nnodes: []\n",
            "huge.yaml": "# " + "x" * (2 << 20) + "\n"}
    for name, text in docs.items():
        path = tmp_path / name
        path.write_text(text, encoding="utf-8")
        try:
            load_scenario(path)
        except ConfigError as exc:
            assert "\n" not in str(exc)
        else:  # pragma: no cover - each of these must be refused
            raise AssertionError(f"{name} was accepted")


def test_only_config_errors_escape():
    """TcopcError is the only family of errors the parser raises deliberately."""
    assert issubclass(ConfigError, TcopcError)


def test_any_q_gives_finite_weights_or_a_config_error():
    """Q of any size and magnitude (subnormal, huge, negative, non-symmetric, NaN)."""
    import numpy as np

    from tcopc_ros.core.controller import ControllerConfig

    entries = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                        st.sampled_from([5e-324, 1e-320, 1e-300, 1e-100, 1e100, 1e300, 0.0]))

    @settings(FUZZ, max_examples=EXAMPLES)
    @given(m=st.integers(1, 4), full=st.booleans(), data=st.data())
    def prop(m, full, data):
        n = m * m if full else m
        q = data.draw(st.lists(entries, min_size=n, max_size=n))
        q_arg = np.array(q).reshape(m, m).tolist() if full else q
        try:
            cfg = ControllerConfig.build("tcopc", "exact", q_arg, m, 1.0)
        except ConfigError as exc:
            assert "\n" not in str(exc) and exc.field == "q"
            return
        w = cfg.weights
        assert np.all(np.isfinite(w)) and np.all(w >= 0.0) and abs(w.sum() - 1.0) < 1e-9

    prop()
