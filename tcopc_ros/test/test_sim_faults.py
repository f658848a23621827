"""Injected faults in the offline engines: the relay's models, seeded as the relay seeds them.

- the vectorized verdicts (:meth:`StreamFaults.apply_array`, the compiled engine's) equal
  the per-sample ones (:meth:`StreamFaults.apply`, the relay's and the reference engine's)
  to the bit, draws included;
- for the same send times the offline engines decide what the delay relay decides: the
  relay's own parameter path (``scenario_to_params`` → ``declare_fault_params``) and its
  own sample path (``RelayRun.enqueue``/``release_due``), no ROS process;
- reference and compiled engines give the same summaries with faults (1e-9), fault counts
  equal; seeds reproducible; E ≥ 0 for tcopc exact; fault-free runs unchanged;
- a study varies fault parameters (``nodes[*].faults.backward.loss``) and ``fault_seed``.
"""

from __future__ import annotations

import copy
import heapq
import inspect
import json
import math
import zlib
from types import SimpleNamespace

import numpy as np
import pytest
from test_sim_kernel import differing, random_network

from tcopc_ros.core.delay import FaultyDelayLine, SinusoidDelay
from tcopc_ros.core.faults import (
    DIRECTIONS,
    FORWARDED,
    LOST,
    SILENCED,
    StreamFaults,
    faulty_release,
    stream_faults_from_config,
    stream_rng,
)
from tcopc_ros.scenario import load_scenario, parse_scenario
from tcopc_ros.sim import kernel
from tcopc_ros.sim.faults import LineFaults, has_faults
from tcopc_ros.sim.kernel.prepare import prepare_inputs as prepare
from tcopc_ros.sim.simulator import build_network, simulate
from tcopc_ros.sim.summary import energy_tolerance, summarize, summary_from_stats
from tcopc_ros.wire import topics as T
from tcopc_ros.wire.node_params import scenario_to_params

CONFIGS = [
    {"loss": 0.3},
    {"loss": {"model": "gilbert_elliott", "p_gb": 0.05, "p_bg": 0.2}},
    {"loss": {"model": "gilbert_elliott", "p_gb": 0.3, "p_bg": 0.6, "loss_good": 0.1,
              "loss_bad": 0.8, "start_bad": True}},
    {"loss": {"model": "gilbert_elliott", "p_gb": 1.0, "p_bg": 0.0}},      # absorbed in bad
    {"jitter": {"max": 0.005}},
    {"jitter": {"max": 0.02, "std": 0.006}, "spikes": [[0.1, 0.2, 0.3], [0.15, 0.25, 0.05]]},
    {"silence": [[0.2, 0.3], [0.25, 0.4]], "loss": 0.1, "jitter": {"max": 0.01}},
    {"loss": {"model": "ge", "p_gb": 0.02, "p_bg": 0.25}, "jitter": {"max": 0.003, "std": 0.001},
     "spikes": [[0.05, 0.06, 0.5]], "silence": [[0.3, 0.31]]},
]


@pytest.mark.parametrize("cfg", CONFIGS)
@pytest.mark.parametrize("seed", [0, 7, 123456])
def test_vectorized_verdicts_are_the_per_sample_ones(cfg, seed):
    config = stream_faults_from_config(cfg)
    t = np.arange(600) * 0.001
    d = SinusoidDelay(0.1, share=0.5).delays(t)
    one = StreamFaults(config, stream_rng(seed, 1, 1))
    verdicts = [one.apply(float(a), float(b)) for a, b in zip(t, d)]
    many = StreamFaults(config, stream_rng(seed, 1, 1))
    # in chunks (and an empty one): the generators and the chain state carry over
    parts = [many.apply_array(t[a:b], d[a:b]) for a, b in ((0, 0), (0, 1), (1, 250), (250, 600))]
    status = np.concatenate([p[0] for p in parts])
    extra = np.concatenate([p[1] for p in parts])
    assert status.tolist() == [v.status for v in verdicts]
    assert extra.tolist() == [v.extra for v in verdicts]          # to the bit
    assert many.counts == one.counts
    # mixing both kinds: the draws continue where the other left off
    tail_t, tail_d = t[:50] + 1.0, d[:50]
    a = [one.apply(float(x), float(y)).status for x, y in zip(tail_t, tail_d)]
    assert many.apply_array(tail_t, tail_d)[0].tolist() == a
    release, st = faulty_release(StreamFaults(config, stream_rng(seed, 1, 1)), t, d)
    assert np.array_equal(st, status)
    assert np.all(np.isinf(release[status != FORWARDED]))
    ok = status == FORWARDED
    assert np.array_equal(release[ok], t[ok] + (d[ok] + extra[ok]))


def test_gilbert_elliott_vectorized_chain_matches_a_loop():
    rng = np.random.default_rng(3)
    for _ in range(200):
        p_gb, p_bg = rng.uniform(0, 1, 2)
        cfg = stream_faults_from_config({"loss": {"model": "gilbert_elliott", "p_gb": p_gb,
                                                  "p_bg": p_bg, "loss_good": 0.2,
                                                  "loss_bad": 0.9,
                                                  "start_bad": bool(rng.integers(2))}})
        seed = int(rng.integers(1000))
        n = int(rng.integers(1, 60))
        t = np.arange(n) * 0.01
        a = StreamFaults(cfg, stream_rng(seed, 0, 0))
        b = StreamFaults(cfg, stream_rng(seed, 0, 0))
        assert a.apply_array(t, t)[0].tolist() == [b.apply(x, x).status for x in t]
        assert a._loss_state == b._loss_state


# --------------------------------------------------------------- the relay's own path
class _FlatParams:
    """The relay's ``Params.get`` over a flat ``{name: value}`` mapping (no ROS node)."""

    def __init__(self, nested: dict) -> None:
        self.values: dict = {}

        def flatten(prefix, value):
            if isinstance(value, dict):
                for k, v in value.items():
                    flatten(f"{prefix}.{k}" if prefix else str(k), v)
            else:
                self.values[prefix] = value
        flatten("", nested)

    def get(self, name, default, description, **_kw):
        return self.values.get(name, default)


class _SendTime:
    """A source timestamp whose ``* 1e-9`` is exactly ``t`` (the relay's t_send = t)."""

    def __init__(self, t: float) -> None:
        self.t = t

    def __mul__(self, _other):
        return self.t


def _fault_scenario(seed: int, dof: int = 1, duration: float = 1.0):
    raw = copy.deepcopy(load_scenario("paper-sine").source)
    raw.update(duration=duration, dof=dof, fault_seed=seed)
    raw["nodes"][0]["faults"] = {"forward": {"loss": 0.2, "jitter": {"max": 0.004}},
                                 "backward": {"loss": {"model": "gilbert_elliott", "p_gb": 0.05,
                                                       "p_bg": 0.2},
                                              "silence": [[0.4, 0.55]]}}
    raw["nodes"][2]["faults"] = {"backward": {"jitter": {"max": 0.01, "std": 0.004},
                                              "spikes": [[0.3, 0.35, 0.2]]},
                                 "forward": {"silence": [{"start": 0.7, "end": 0.75}]}}
    return parse_scenario(raw)


@pytest.mark.parametrize("seed", [0, 42])
def test_offline_engines_draw_the_relays_verdicts(seed):
    """The delay relay's parameters and sample path, fed the offline send times n·ΔT."""
    from tcopc_ros.ros import delay_relay

    sc = _fault_scenario(seed)
    names, m, total, dt = sc.node_names, len(sc.nodes), sc.steps, sc.dt
    # the relay seeds stream k = 2i + d with stream_rng(fault.seed, i, d) (checked here,
    # since its constructor needs a ROS node)
    assert 'StreamFaults(cfg, stream_rng(p["fault_seed"], i, d))' in inspect.getsource(
        delay_relay.RelayRun.__init__)
    params = scenario_to_params(sc)["delay_relay"]
    relay_seed, configs = delay_relay.declare_fault_params(_FlatParams(params), names)
    assert relay_seed == sc.fault_seed
    faults, profs = [], []
    for i, spec in enumerate(sc.nodes):
        for d, direction in enumerate(DIRECTIONS):
            cfg = configs[f"{names[i]}/{direction}"]
            faults.append(StreamFaults(cfg, stream_rng(relay_seed, i, d)) if cfg.active else None)
            profs.append(spec.forward if d == 0 else spec.backward)
    n_streams = 2 * m
    relay = SimpleNamespace(
        t0_epoch=0.0, t0=0.0, profs=profs, faults=faults, seq=[0] * n_streams,
        lost=[0] * n_streams, silenced=[0] * n_streams, forwarded=[0] * n_streams,
        stale=[0] * n_streams, last_sent=[-math.inf] * n_streams, rows=[], heap=[],
        counter=0, lateness=[], pubs=[SimpleNamespace(publish=lambda _p: None)] * n_streams,
        _values=lambda _payload: (0.0,) * sc.dof)
    for n in range(total):          # in send order, per stream as the relay receives them
        for k in range(n_streams):
            delay_relay.RelayRun.enqueue(relay, _SendTime(n * dt), k, b"")
    # release what the offline receivers polled by their last step
    last_poll = (total - 1) * dt + 1e-9
    delay_relay.RelayRun.release_due(relay, last_poll, lambda: last_poll)
    rows = np.array([r[:7] for r in relay.rows])
    relay_status = {k: np.full(total, -1) for k in range(n_streams)}
    for link, d, seq, _t, _target, _release, status in rows:
        relay_status[int(2 * link + d)][int(seq)] = int(status)
    code = {LOST: T.RELAY_STATUS_FAULT["lost"], SILENCED: T.RELAY_STATUS_FAULT["silenced"]}

    line_faults = prepare(sc).faults
    _hub, _nodes, forward, backward = build_network(sc)
    lines = forward + backward
    for k in range(n_streams):
        i, d = divmod(k, 2)
        offline = line_faults.status[d * m + i]
        st = relay_status[k]
        if offline is None:
            assert faults[k] is None and not np.any(np.isin(st, list(code.values())))
            continue
        for verdict in (LOST, SILENCED):
            assert np.array_equal(st == code[verdict], offline == verdict), (k, verdict)
        # the reference engine's line draws the same verdicts and releases on the same time
        line = lines[d * m + i]
        assert isinstance(line, FaultyDelayLine)
        targets = {int(r[2]): r[4] for r in rows if int(2 * r[0] + r[1]) == k}
        targets.update({item[3]: item[5] for item in relay.heap if item[2] == k})  # not due
        for n in range(total):
            release = line.send(n * dt, np.zeros(sc.dof))
            if offline[n] == FORWARDED:
                assert release == n * dt + targets[n]       # the relay's t_send + target
            else:
                assert math.isinf(release)
        line.receive(last_poll)
        # newest-wins: the relay's stale drops among what the receiver saw by its last poll
        assert line.stale_dropped == relay.stale[k]
        assert line.lost == relay.lost[k] and line.silenced == relay.silenced[k]
    assert sum(relay.lost) > 0 and sum(relay.silenced) > 0 and sum(relay.stale) > 0


# ------------------------------------------------------------------- the two engines
MIXES = [
    {"backward": {"loss": 0.3}},
    {"backward": {"loss": {"model": "gilbert_elliott", "p_gb": 0.05, "p_bg": 0.2}},
     "forward": {"loss": {"model": "gilbert_elliott", "p_gb": 0.1, "p_bg": 0.3,
                          "loss_good": 0.05, "loss_bad": 0.7}}},
    {"forward": {"jitter": {"max": 0.008}}, "backward": {"jitter": {"max": 0.01, "std": 0.004}}},
    {"backward": {"silence": [[0.2, 0.35]], "spikes": [[0.1, 0.15, 0.2]]},
     "forward": {"silence": [[0.4, 0.45]], "loss": 0.1}},
]


def _with_faults(sc, rng, mix: dict, seed: int):
    raw = copy.deepcopy(sc.source)
    raw["fault_seed"] = seed
    for node in raw["nodes"]:
        if rng.random() < 0.7:
            node["faults"] = copy.deepcopy(mix)
    return parse_scenario(raw)


@pytest.mark.parametrize("mix", range(len(MIXES)))
@pytest.mark.parametrize("dof", [1, 2, 3])
@pytest.mark.parametrize("kind", ["tcopc", "tdpa", "none"])
def test_engines_agree_with_faults(mix, dof, kind):
    rng = np.random.default_rng(zlib.crc32(f"faults-{mix}-{dof}-{kind}".encode()))
    for seed in (int(rng.integers(2**31)), 3):
        base = random_network(rng, "paper-sine", 0.6, dof=dof, kind=kind)
        sc = _with_faults(base, rng, MIXES[mix], seed)
        if not has_faults(sc):
            continue
        result = simulate(sc)
        reference = summarize(result)
        compiled = summary_from_stats(sc, kernel.stats_compiled(sc))
        assert not differing(reference, compiled), differing(reference, compiled)
        recorded = summarize(kernel.simulate_compiled(sc))
        assert not differing(reference, recorded), differing(reference, recorded)
        assert reference["fault_counts"] == compiled["fault_counts"] == recorded["fault_counts"]
        assert reference["samples_lost_injected"] == compiled["samples_lost_injected"]
        assert reference["fault_counts"]["injected"] and reference["fault_counts"]["seed"] == seed
        if kind == "tcopc":
            assert reference["min_energy"] >= -energy_tolerance(reference["injected_energy"])


def test_jitter_reorders_and_counts_stale_in_both_engines():
    sc = _fault_scenario(5, duration=1.5)
    ref, fast = summarize(simulate(sc)), summarize(kernel.simulate_compiled(sc))
    assert ref["fault_counts"] == fast["fault_counts"]
    f = ref["fault_counts"]
    assert f["forward"]["stale"][0] > 0 and f["backward"]["stale"][2] > 0     # jitter
    assert f["backward"]["silenced"][0] > 0 and f["forward"]["silenced"][2] > 0
    assert f["forward"]["lost_injected"][0] > 0 and f["backward"]["lost_injected"][0] > 0
    assert f["forward"]["lost_injected"][1:] == [0, 0]
    assert ref["stale_samples_dropped"] == sum(f["forward"]["stale"] + f["backward"]["stale"])
    assert ref["samples_lost_injected"] == sum(f["forward"]["lost_injected"]
                                               + f["forward"]["silenced"]
                                               + f["backward"]["lost_injected"]
                                               + f["backward"]["silenced"])
    assert ref["passive"]


def test_silence_window_holds_the_last_force():
    raw = copy.deepcopy(load_scenario("paper-sine").source)
    raw.update(duration=1.0, fault_seed=1)
    raw["nodes"][1]["faults"] = {"backward": {"silence": [[0.4, 0.6]]}}
    sc = parse_scenario(raw)
    for result in (simulate(sc), kernel.simulate_compiled(sc)):
        u = result.forces_received[:, 1, 0]
        # nothing sent into [0.4, 0.6) nor in transit then arrives: the held force is
        # constant from the last arrival before 0.4 s until the first one sent after 0.6 s
        window = (result.time >= 0.4) & (result.time < 0.6)
        assert np.all(u[window] == u[window][0])
        assert np.any(np.diff(u[result.time >= 0.7]) != 0)


def test_fault_seeds_are_reproducible_and_independent():
    a1 = summarize(kernel.simulate_compiled(_fault_scenario(11)))
    a2 = summary_from_stats(_fault_scenario(11), kernel.stats_compiled(_fault_scenario(11)))
    b = summarize(kernel.simulate_compiled(_fault_scenario(12)))
    assert a1["fault_counts"] == a2["fault_counts"] and a1["min_energy"] == a2["min_energy"]
    assert a1["fault_counts"] != b["fault_counts"]
    # streams are independent of each other: a fault added on another link leaves a
    # stream's draws unchanged
    raw = copy.deepcopy(_fault_scenario(11).source)
    raw["nodes"][1]["faults"] = {"backward": {"loss": 0.5}}
    c = summarize(kernel.simulate_compiled(parse_scenario(raw)))
    for direction in DIRECTIONS:
        for key in ("lost_injected", "silenced"):
            assert c["fault_counts"][direction][key][0] == a1["fault_counts"][direction][key][0]
    assert c["fault_counts"]["backward"]["lost_injected"][1] > 0


def test_fault_free_runs_are_unchanged():
    sc = load_scenario("paper-impulse").with_overrides(duration=0.5)
    inputs = prepare(sc)
    assert inputs.faults is None and not LineFaults(sc).active
    s = summarize(kernel.simulate_compiled(sc))
    assert s["samples_lost_injected"] == 0
    assert s["fault_counts"] == {"injected": False, "seed": 0, **{
        d: {"lost_injected": [0] * 3, "silenced": [0] * 3, "stale": [0] * 3}
        for d in DIRECTIONS}}
    assert not differing(s, summarize(simulate(sc)))


def test_a_run_cut_at_divergence_counts_only_what_it_sent():
    rng = np.random.default_rng(8)
    for _ in range(6):
        sc = _with_faults(random_network(rng, "paper-sine", 1.0, kind="none"), rng,
                          MIXES[3], int(rng.integers(100)))
        ref = summarize(simulate(sc))
        if not ref["diverged"] or not has_faults(sc):
            continue
        fast = summary_from_stats(sc, kernel.stats_compiled(sc))
        assert ref["steps"] < sc.steps and fast["fault_counts"] == ref["fault_counts"]
        return
    pytest.fail("no diverging run with faults drawn")


# ------------------------------------------------------------------------ studies
def test_a_study_varies_fault_parameters(tmp_path):
    from tcopc_ros.study.sampling import sample_networks, variant_scenario
    from tcopc_ros.study.spec import parse_study

    raw = {"name": "lossy", "base": "paper-impulse", "runs": 3, "seed": 4,
           "set": {"duration": 0.3},
           "vary": {"nodes[*].faults.backward.loss": {"uniform": [0.0, 0.2]},
                    "nodes[1].faults.forward.jitter.max": {"uniform": [0.001, 0.01]},
                    "fault_seed": {"integer": [0, 1000]}}}
    spec = parse_study(copy.deepcopy(raw))
    nets = sample_networks(spec)
    again = sample_networks(parse_study(copy.deepcopy(raw)))
    assert [n.scenario for n in nets] == [n.scenario for n in again]    # deterministic
    seeds = [n.scenario["fault_seed"] for n in nets]
    assert len(set(seeds)) == 3
    for net in nets:
        sc = parse_scenario(variant_scenario(net.scenario, spec.variants[0]))
        losses = [spec_.faults["backward"].loss.p for spec_ in sc.nodes]
        assert all(0.0 <= p <= 0.2 for p in losses) and len(set(losses)) == 3
        assert 0.001 <= sc.nodes[1].faults["forward"].jitter.max <= 0.01
    out = json.dumps([n.values for n in nets])
    assert "nodes[2].faults.backward.loss" in out and "fault_seed" in out


def test_tcopc_sim_prints_fault_counts(tmp_path, capsys):
    from tcopc_ros.cli.sim import main

    sc = _fault_scenario(3, duration=0.5)
    path = tmp_path / "faulty.yaml"
    path.write_text(json.dumps(sc.source), encoding="utf-8")
    assert main(["--scenario", str(path), "--out", str(tmp_path / "out")]) == 0
    out = capsys.readouterr().out
    assert "faults (seed 3)" in out and "lost" in out and "silenced" in out
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["fault_counts"]["injected"] and summary["samples_lost_injected"] > 0


def test_offline_heap_order_is_the_relays():
    """The relay releases by (release, arrival counter); DelayLine by (release, t_send,
    sequence): for one stream in send order the same order, so the same stale samples."""
    rel = [0.3, 0.1, 0.1, 0.2]
    heap = []
    for j, r in enumerate(rel):
        heapq.heappush(heap, (r, j))
    relay_order = [heapq.heappop(heap)[1] for _ in rel]
    assert relay_order == sorted(range(4), key=lambda j: (rel[j], j * 0.001, j))


def test_offline_bag_logs_the_faults_as_the_relay_does(tmp_path, capsys):
    """``tcopc_sim --bag`` with faults: relay/log statuses 2/3, relay/info names the faults,
    and tcopc_analyze's report agrees with summary.json on every shared key."""
    from tcopc_ros.analysis import analyze
    from tcopc_ros.cli.sim import main

    sc = _fault_scenario(9, duration=1.0)
    path = tmp_path / "faulty.yaml"
    path.write_text(json.dumps(sc.source), encoding="utf-8")
    out = tmp_path / "run"
    assert main(["--scenario", str(path), "--no-figures", "--bag", "--out", str(out)]) == 0
    capsys.readouterr()
    code = analyze([out], out / "analysis", figures=False, quiet=True)
    report = json.loads((out / "analysis" / "report.json").read_text())
    assert code == 0, report["invariants"]["failed"]
    summary = json.loads((out / "summary.json").read_text())
    for key in ("samples_lost_injected", "min_energy", "steps", "dissipated_energy"):
        assert report[key] == summary[key], key
    # the bag's relay/log also holds what is released while the run winds down (as the
    # relay's does): stale drops after the last step add to the report's counts
    rc, sc_ = report["fault_counts"], summary["fault_counts"]
    assert (rc["injected"], rc["seed"]) == (sc_["injected"], sc_["seed"])
    for direction in DIRECTIONS:
        for key in ("lost_injected", "silenced"):
            assert rc[direction][key] == sc_[direction][key]
        assert all(a >= b for a, b in zip(rc[direction]["stale"], sc_[direction]["stale"]))
    streams = report["faults"]["streams"]
    for direction in DIRECTIONS:
        for i, name in enumerate(sc.node_names):
            e = streams[name][direction]
            c = summary["fault_counts"][direction]
            assert (e["lost_injected"], e["silenced"]) == (c["lost_injected"][i],
                                                           c["silenced"][i])
    assert report["faults"]["injected"]["fault_seed"] == 9
    assert set(report["faults"]["injected"]["faults"]) == {"node1/forward", "node1/backward",
                                                           "node3/forward", "node3/backward"}
    assert streams["node1"]["forward"]["extra_delay"]["max"] <= 0.004
