"""Fuzzing the message-decoding paths of the nodes: raw CDR bytes in, never a crash.

What a node does with every message it takes (raw CDR ``Float64MultiArray`` bytes):
:func:`tcopc_ros.wire.cdr.decode_f64`, then :func:`tcopc_ros.wire.hub_driver.validate_values`
(the hub's force inputs and operator-force topic, the remote node's commands), then a model
step. Inputs: random bytes, valid messages (empty layout and the relay's two-dimension
layout) truncated, bit-flipped, with absurd element counts or label lengths, garbage
appended, the big-endian encapsulation, ``bytes``/``bytearray``/``memoryview``.

Properties: ``decode_f64`` either raises :class:`~tcopc_ros.wire.cdr.DecodeError` or returns
a 1-D float64 array no larger than the message (a claimed length of 2³²−1 allocates nothing);
an unmodified message decodes to exactly what was encoded; validation returns ``None`` or a
reason, never raises; the remote node's command path and the hub driver's tick never raise
and never publish a non-finite value.

The node paths are the nodes' own rclpy-free functions:
:func:`tcopc_ros.wire.samples.remote_command`
(what ``remote_node`` does with every command) and :func:`tcopc_ros.wire.samples.read_sample`
(what ``hub_node`` does with every force), driven through :func:`hub_force_path` (one tick).
"""

from __future__ import annotations

import math
import os
import struct
import tracemalloc

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tcopc_ros.wire.cdr import MAX_ELEMENTS, DecodeError, decode_f64, encode_f64, encode_rows
from tcopc_ros.wire.hub_driver import validate_sample, validate_values
from tcopc_ros.wire.samples import read_sample, remote_command

#: Hypothesis cases per test (structure-aware, shrinking); the brute-force test adds
#: :data:`BRUTE_FORCE` seeded random mutations (fast, no shrinking). ``TCOPC_FUZZ_EXAMPLES``
#: raises both.
EXAMPLES = int(os.environ.get("TCOPC_FUZZ_EXAMPLES", "0")) or 2_000
BRUTE_FORCE = max(50_000, 5 * EXAMPLES)
FUZZ = settings(max_examples=EXAMPLES, deadline=None, derandomize=True, database=None,
                suppress_health_check=list(HealthCheck))

FLOATS = st.floats(allow_nan=True, allow_infinity=True, width=64)
LABELS = st.text(max_size=12)


@st.composite
def valid_messages(draw) -> tuple[bytes, np.ndarray]:
    """A message the nodes publish (empty layout) or the relay's log (2-D layout)."""
    if draw(st.booleans()):
        values = np.array(draw(st.lists(FLOATS, max_size=16)), dtype=float)
        return encode_f64(values), values
    n, k = draw(st.integers(0, 4)), draw(st.integers(1, 4))
    values = np.array(draw(st.lists(FLOATS, min_size=n * k, max_size=n * k)), dtype=float)
    return encode_rows(values.reshape(n, k), draw(LABELS), draw(LABELS)), values


@st.composite
def mutated_messages(draw) -> bytes:
    """A valid message broken one (or a few) of the ways a network or an attacker would."""
    data = bytearray(draw(valid_messages())[0])
    for _ in range(draw(st.integers(1, 3))):
        how = draw(st.sampled_from(["truncate", "flip", "length", "dims", "append",
                                    "header", "label"]))
        if how == "truncate" and data:
            del data[draw(st.integers(0, len(data) - 1)):]
        elif how == "flip" and data:
            i = draw(st.integers(0, len(data) - 1))
            data[i] ^= 1 << draw(st.integers(0, 7))
        elif how == "length" and len(data) >= 16:
            # the element count of an empty-layout message sits at bytes 12..15
            data[12:16] = struct.pack("<I", draw(st.sampled_from(
                [0, 1, 2**16, MAX_ELEMENTS, MAX_ELEMENTS + 1, 2**31, 2**32 - 1])))
        elif how == "dims" and len(data) >= 8:
            data[4:8] = struct.pack("<I", draw(st.sampled_from([1, 2, 64, 65, 2**32 - 1])))
        elif how == "append":
            data += draw(st.binary(max_size=24))
        elif how == "header" and len(data) >= 4:
            data[0:4] = draw(st.sampled_from([b"\x00\x00\x00\x00", b"\x00\x01\x00\x00",
                                              b"\x00\x02\x00\x00", b"\xff\xff\xff\xff"]))
        elif how == "label" and len(data) >= 12:
            data[8:12] = struct.pack("<I", draw(st.sampled_from([0, 4095, 4096, 4097,
                                                                 2**32 - 1])))
    return bytes(data)


ANY_BYTES = st.one_of(st.binary(max_size=64), mutated_messages(),
                      valid_messages().map(lambda m: m[0]))


def _as(kind: str, data: bytes):
    return {"bytes": data, "bytearray": bytearray(data), "memoryview": memoryview(data)}[kind]


def checked_decode(data) -> np.ndarray | None:
    """decode_f64 with the properties of the module docstring asserted; None if refused."""
    try:
        arr = decode_f64(data)
    except DecodeError:
        return None
    assert isinstance(arr, np.ndarray) and arr.dtype == np.float64 and arr.ndim == 1
    assert arr.size <= MAX_ELEMENTS and 8 * arr.size <= len(bytes(data))
    return arr


def test_decode_only_decode_error_or_a_bounded_array():
    count = [0]

    @FUZZ
    @given(data=ANY_BYTES, kind=st.sampled_from(["bytes", "bytearray", "memoryview"]),
           dof=st.integers(1, 3), limit=st.sampled_from([1e6, 1e9, 1e12]))
    def prop(data, kind, dof, limit):
        count[0] += 1
        arr = checked_decode(_as(kind, data))
        if arr is not None:
            why = validate_sample(arr, dof, limit)
            assert why is None or isinstance(why, str)
            assert validate_values(arr.tolist(), dof, limit) == why
            if why is None:
                assert np.all(np.isfinite(arr)) and np.all(np.abs(arr) <= limit)

    prop()
    assert count[0] >= EXAMPLES


def test_brute_force_mutations_of_valid_messages():
    """:data:`BRUTE_FORCE` seeded random truncations, bit flips, splices and length fields."""
    rng = np.random.default_rng(20240501)
    seeds = [encode_f64(rng.normal(size=k)) for k in (0, 1, 2, 3, 7)]
    seeds += [encode_rows(rng.normal(size=(n, k)), "rows", "fields") for n, k in
              ((0, 7), (1, 7), (5, 7), (2, 3))]
    seeds.append(encode_f64([math.nan, math.inf, -math.inf, 5e-324]))
    decoded = refused = 0
    for _ in range(BRUTE_FORCE):
        data = bytearray(seeds[rng.integers(len(seeds))])
        how = rng.integers(5)
        if how == 0 and data:
            del data[rng.integers(len(data)):]
        elif how == 1:
            for _ in range(rng.integers(1, 4)):
                i = rng.integers(len(data))
                data[i] ^= 1 << int(rng.integers(8))
        elif how == 2 and len(data) >= 8:
            i = int(rng.integers(len(data) - 3))
            data[i:i + 4] = struct.pack("<I", int(rng.choice(
                [0, 1, 255, 4096, MAX_ELEMENTS, MAX_ELEMENTS + 1, 2**31, 2**32 - 1])))
        elif how == 3:
            data = data[:rng.integers(len(data) + 1)] + rng.bytes(int(rng.integers(0, 32)))
        else:
            data = bytearray(rng.bytes(int(rng.integers(0, 80))))
        arr = checked_decode(bytes(data))
        if arr is None:
            refused += 1
            continue
        decoded += 1
        assert validate_values(arr.tolist(), 1, 1e9) == validate_sample(arr, 1, 1e9)
    assert decoded > 1000 and refused > 1000, (decoded, refused)


def test_valid_messages_decode_exactly():
    @settings(FUZZ, max_examples=min(EXAMPLES, 1000))
    @given(msg=valid_messages())
    def prop(msg):
        data, values = msg
        arr = decode_f64(data)
        np.testing.assert_array_equal(arr.view(np.uint64), values.reshape(-1).view(np.uint64))

    prop()


def test_absurd_lengths_allocate_nothing():
    """A message claiming 2^32-1 elements (or 65 dims, or a 4 GB label) is refused cheaply."""
    small = encode_f64([1.0, 2.0])
    cases = [small[:12] + struct.pack("<I", n) + small[16:] for n in
             (MAX_ELEMENTS + 1, 2**31, 2**32 - 1, 3)]
    cases += [small[:4] + struct.pack("<I", 2**32 - 1) + small[8:],
              encode_rows(np.zeros((1, 1)), "x", "y")[:8] + struct.pack("<I", 2**32 - 1)
              + b"\x00" * 64]
    tracemalloc.start()
    try:
        for data in cases * 50:
            assert checked_decode(data) is None
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 1 << 20, peak


# ------------------------------------------------------------------ the nodes' paths
_REMOTE: dict = {}


def _remote(dof: int):
    if dof not in _REMOTE:
        from tcopc_ros.core.remote import RemoteNode, RemoteNodeModel

        _REMOTE[dof] = RemoteNode(RemoteNodeModel("n", "-20*s - 10 - 800/s", 100.0), 1e-3, dof)
    return _REMOTE[dof]


COMMANDS = st.one_of(
    ANY_BYTES,
    st.lists(st.one_of(st.floats(-1e6, 1e6), st.sampled_from([0.0, 5e-324, 1e6, -1e6])),
             min_size=1, max_size=2).map(encode_f64))


def test_remote_node_command_path_never_raises_and_publishes_finite_forces():
    count = [0]

    @settings(FUZZ, max_examples=min(EXAMPLES, 1500))
    @given(msgs=st.lists(COMMANDS, min_size=1, max_size=8), dof=st.integers(1, 2))
    def prop(msgs, dof):
        count[0] += 1
        core = _remote(dof)
        core.state[:] = 0.0                      # each sequence starts at rest
        for raw in msgs:
            payload, why = remote_command(core, raw, dof, 1e6)
            assert (payload is None) != (why is None)
            if payload is not None:
                force = decode_f64(payload)
                assert force.shape == (dof,) and np.all(np.isfinite(force))

    prop()
    assert count[0] >= min(EXAMPLES, 1500)


def hub_force_path(driver, n: int, raws: list, force_limit: float) -> list[float]:
    """One hub tick as ``hub_node`` runs it: :func:`read_sample` per link, then the step."""
    rows, fresh = [], []
    for raw in raws:
        got, _why = read_sample(raw, driver.dof, force_limit)
        rows.append(got if got is not None else [math.nan] * driver.dof)
        fresh.append(0.0 if got is None else 1.0)
    return driver.step_rows(n, rows, fresh, 0.0)


def test_hub_tick_never_raises_on_garbage_forces():
    from tcopc_ros.scenario import load_scenario
    from tcopc_ros.wire.hub_driver import HubDriver
    from tcopc_ros.wire.node_params import scenario_to_params

    params = scenario_to_params(load_scenario("paper-impulse"))["hub"]
    count = [0]

    @settings(FUZZ, max_examples=min(EXAMPLES, 1000))
    @given(ticks=st.lists(st.lists(COMMANDS, min_size=3, max_size=3), min_size=1, max_size=6),
           limit=st.sampled_from([1e3, 1e9, 1e12]))
    def prop(ticks, limit):
        count[0] += 1
        driver = HubDriver({**params, "force_limit": limit})
        for n, raws in enumerate(ticks):
            state = hub_force_path(driver, n, raws, limit)
            assert len(state) == driver.size
            assert not any(math.isnan(v) for v in state)
            assert driver.last.energy >= -1e-9 * max(1.0, abs(driver.core.operator_work))

    prop()
    assert count[0] >= min(EXAMPLES, 1000)
