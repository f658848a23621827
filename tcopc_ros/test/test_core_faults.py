"""Network fault models (tcopc_ros.core.faults): statistics, determinism, validation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tcopc_ros.core.delay import ConstantDelay, DelayLine
from tcopc_ros.core.faults import (
    FORWARDED,
    LOST,
    SILENCED,
    BernoulliLoss,
    DelaySpike,
    FaultConfig,
    GilbertElliottLoss,
    Jitter,
    SilenceWindow,
    StreamFaults,
    ge_mean_burst,
    ge_stationary_loss,
    link_faults_from_config,
    stream_faults_from_config,
    stream_faults_from_params,
    stream_rng,
)
from tcopc_ros.errors import ConfigError

N = 20_000
DT = 1e-3


def _run(cfg: FaultConfig, seed: int = 1, n: int = N, delay: float = 0.05):
    faults = StreamFaults(cfg, np.random.default_rng(seed))
    t = np.arange(n) * DT
    return faults.apply_many(t, np.full(n, delay))


def _runs(mask: np.ndarray) -> np.ndarray:
    """Lengths of the runs of True in ``mask``."""
    padded = np.concatenate([[False], mask, [False]]).astype(np.int8)
    edges = np.flatnonzero(np.diff(padded))
    return edges[1::2] - edges[::2]


# ---------------------------------------------------------------------- loss
@pytest.mark.parametrize("p", [0.1, 0.5, 0.9])
def test_bernoulli_rate_within_binomial_bounds(p):
    status, extra = _run(FaultConfig(loss=BernoulliLoss(p)), seed=7)
    rate = np.mean(status == LOST)
    sigma = math.sqrt(p * (1 - p) / N)
    assert abs(rate - p) < 5 * sigma, (rate, p)
    assert set(np.unique(status)) <= {FORWARDED, LOST}
    np.testing.assert_array_equal(extra, 0.0)
    # independent losses: loss runs are geometric with mean 1/(1-p)
    assert np.mean(_runs(status == LOST)) == pytest.approx(1 / (1 - p), rel=0.1)


def test_bernoulli_edges():
    assert np.all(_run(FaultConfig(loss=BernoulliLoss(0.0)), n=2000)[0] == FORWARDED)
    assert np.all(_run(FaultConfig(loss=BernoulliLoss(1.0)), n=2000)[0] == LOST)


def test_gilbert_elliott_rate_and_burst_lengths():
    ge = GilbertElliottLoss(p_gb=0.05, p_bg=0.2)            # loss_good 0, loss_bad 1
    status, _ = _run(FaultConfig(loss=ge), seed=3, n=50_000)
    lost = status == LOST
    assert ge.mean_loss == pytest.approx(0.05 / 0.25)
    assert np.mean(lost) == pytest.approx(0.2, abs=0.02)
    bursts = _runs(lost)
    # bad periods are geometric with mean 1/p_bg = 5 samples; good periods 1/p_gb = 20
    assert ge_mean_burst(0.2) == 5.0
    assert np.mean(bursts) == pytest.approx(5.0, rel=0.1)
    assert np.mean(_runs(~lost)) == pytest.approx(20.0, rel=0.1)
    assert bursts.max() > 20          # bursty: far longer runs than Bernoulli(0.2) gives
    bern, _ = _run(FaultConfig(loss=BernoulliLoss(0.2)), seed=3, n=50_000)
    assert np.mean(_runs(bern == LOST)) < 1.5


def test_gilbert_elliott_partial_losses_in_both_states():
    ge = GilbertElliottLoss(p_gb=0.1, p_bg=0.1, loss_good=0.05, loss_bad=0.6)
    status, _ = _run(FaultConfig(loss=ge), seed=11, n=60_000)
    expected = ge_stationary_loss(0.1, 0.1, 0.05, 0.6)
    assert expected == pytest.approx(0.325)
    assert np.mean(status == LOST) == pytest.approx(expected, abs=0.02)


def test_gilbert_elliott_start_state():
    ge = GilbertElliottLoss(p_gb=0.0, p_bg=0.01, start_bad=True)
    status, _ = _run(FaultConfig(loss=ge), n=300)
    assert status[0] == LOST          # starts bad, and with p_gb = 0 never returns to bad
    assert np.all(status[np.argmax(status == FORWARDED):] == FORWARDED)


# -------------------------------------------------------------------- jitter
def test_uniform_jitter_bounds_and_mean():
    _, extra = _run(FaultConfig(jitter=Jitter(0.02)), seed=5)
    assert extra.min() >= 0.0 and extra.max() <= 0.02
    assert np.mean(extra) == pytest.approx(0.01, rel=0.03)


def test_half_normal_jitter_clipped():
    _, extra = _run(FaultConfig(jitter=Jitter(0.03, std=0.01)), seed=5)
    assert extra.min() >= 0.0 and extra.max() == pytest.approx(0.03)
    # E|N(0, s^2)| = s*sqrt(2/pi) (the clip at 3 s removes 0.3 % of the mass)
    assert np.mean(extra) == pytest.approx(0.01 * math.sqrt(2 / math.pi), rel=0.05)


def test_jitter_reorders_and_newest_wins_drops_stale():
    """Jitter larger than the sample period reorders; the delay line drops the stale ones."""
    faults = StreamFaults(FaultConfig(jitter=Jitter(0.005)), np.random.default_rng(2))
    line = DelayLine(ConstantDelay(0.01), np.zeros(1))
    releases = []
    for j in range(3000):
        t = j * DT
        v = faults.apply(t, 0.01)
        line.profile = ConstantDelay(0.01 + v.extra)   # this sample's own delay
        releases.append(line.send(t, np.array([float(j)])))
    line.receive(10.0)
    releases = np.array(releases)
    reordered = int(np.sum(np.minimum.accumulate(releases[::-1])[::-1][1:] < releases[:-1]))
    assert reordered > 100
    assert line.stale_dropped == reordered
    assert line.released + line.stale_dropped == 3000
    assert line.held[0] == 2999.0          # the newest sample is never stale


# -------------------------------------------------------- spikes and silence
def test_delay_spike_adds_extra_delay_by_send_time():
    cfg = FaultConfig(spikes=(DelaySpike(1.0, 1.3, 2.0), DelaySpike(1.2, 1.4, 0.5)))
    status, extra = _run(cfg, n=2000)
    t = np.arange(2000) * DT
    expected = np.where((t >= 1.0) & (t < 1.3), 2.0, 0.0) + \
        np.where((t >= 1.2) & (t < 1.4), 0.5, 0.0)
    np.testing.assert_allclose(extra, expected, atol=1e-12)
    assert np.all(status == FORWARDED)


def test_silence_drops_everything_in_transit_during_the_window():
    delay = 0.05
    status, _ = _run(FaultConfig(silence=(SilenceWindow(1.0, 1.5),)), n=3000, delay=delay)
    t = np.arange(3000) * DT
    in_window = (t < 1.5) & (t + delay >= 1.0)
    np.testing.assert_array_equal(status == SILENCED, in_window)
    # nothing arrives during [1.0, 1.5); the first sample after it arrives at 1.5 + delay
    arrivals = (t + delay)[status == FORWARDED]
    assert not np.any((arrivals >= 1.0) & (arrivals < 1.5 + delay - 1e-9))


def test_silence_wins_over_loss_and_counts():
    cfg = FaultConfig(loss=BernoulliLoss(0.5), silence=(SilenceWindow(0.5, 1.0),))
    faults = StreamFaults(cfg, np.random.default_rng(4))
    status, _ = faults.apply_many(np.arange(2000) * DT, np.zeros(2000))
    assert np.all(status[500:1000] == SILENCED)
    assert faults.counts == {"forwarded": int(np.sum(status == FORWARDED)),
                             "lost": int(np.sum(status == LOST)), "silenced": 500}


# -------------------------------------------------------------- determinism
def test_same_seed_same_sequence_and_models_independent():
    cfg = FaultConfig(loss=GilbertElliottLoss(0.05, 0.3), jitter=Jitter(0.01))
    a = _run(cfg, seed=99, n=5000)
    b = _run(cfg, seed=99, n=5000)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    c = _run(cfg, seed=100, n=5000)
    assert not np.array_equal(a[0], c[0])
    # the loss pattern does not depend on whether jitter is configured (separate streams)
    loss_only = _run(FaultConfig(loss=GilbertElliottLoss(0.05, 0.3)), seed=99, n=5000)
    np.testing.assert_array_equal(a[0], loss_only[0])


def test_stream_rng_independent_per_link_and_direction():
    draws = {(i, d): stream_rng(7, i, d).random(4).tolist() for i in range(3) for d in (0, 1)}
    assert len({tuple(v) for v in draws.values()}) == 6
    assert stream_rng(7, 1, 0).random(4).tolist() == draws[(1, 0)]


def test_sample_by_sample_equals_many():
    cfg = FaultConfig(loss=BernoulliLoss(0.3), jitter=Jitter(0.01, 0.004),
                      silence=(SilenceWindow(0.2, 0.3),))
    t = np.arange(1000) * DT
    status, extra = StreamFaults(cfg, np.random.default_rng(8)).apply_many(t, np.full(1000, 0.02))
    one = StreamFaults(cfg, np.random.default_rng(8))
    for j in range(1000):
        v = one.apply(float(t[j]), 0.02)
        assert (v.status, v.extra) == (status[j], extra[j])


# ------------------------------------------------------------ configuration
def test_mapping_config_round_trip():
    cfg = {"loss": {"model": "gilbert_elliott", "p_gb": 0.02, "p_bg": 0.25},
           "jitter": {"max": 0.05, "std": 0.01},
           "spikes": [{"start": 1.0, "end": 1.3, "extra": 2.0}],
           "silence": [[2.0, 3.0]]}
    fc = stream_faults_from_config(cfg, "faults.backward")
    assert fc.active
    assert fc.loss == GilbertElliottLoss(0.02, 0.25, 0.0, 1.0)
    assert fc.jitter == Jitter(0.05, 0.01)
    assert fc.spikes == (DelaySpike(1.0, 1.3, 2.0),)
    assert fc.silence == (SilenceWindow(2.0, 3.0),)
    assert stream_faults_from_config(fc.to_dict()) == fc
    assert stream_faults_from_config({"loss": 0.1, "jitter": 0.02}) == \
        FaultConfig(loss=BernoulliLoss(0.1), jitter=Jitter(0.02))
    assert not stream_faults_from_config(None).active
    both = link_faults_from_config({"forward": {"loss": 0.1}})
    assert both["forward"].loss == BernoulliLoss(0.1) and not both["backward"].active


def test_flat_params_equal_mapping():
    flat = stream_faults_from_params({"ge": [0.02, 0.25], "jitter": 0.05, "jitter_std": 0.01,
                                      "spikes": [1.0, 1.3, 2.0], "silence": [2, 3, 4, 5]},
                                     "parameter fault.n1.backward")
    assert flat == FaultConfig(GilbertElliottLoss(0.02, 0.25), Jitter(0.05, 0.01),
                               (DelaySpike(1.0, 1.3, 2.0),),
                               (SilenceWindow(2.0, 3.0), SilenceWindow(4.0, 5.0)))
    assert stream_faults_from_params({"loss": 0.1}, "p").loss == BernoulliLoss(0.1)
    assert not stream_faults_from_params({}, "p").active
    assert stream_faults_from_params({"ge": [0.1, 0.2, 0.01, 0.8]}, "p").loss == \
        GilbertElliottLoss(0.1, 0.2, 0.01, 0.8)


def test_to_params_round_trip():
    cfg = FaultConfig(GilbertElliottLoss(0.02, 0.25, 0.01, 0.9), Jitter(0.05, 0.01),
                      (DelaySpike(1.0, 1.3, 2.0),), (SilenceWindow(2.0, 3.0),))
    assert stream_faults_from_params(cfg.to_params(), "p") == cfg
    bern = FaultConfig(loss=BernoulliLoss(0.1))
    assert stream_faults_from_params(bern.to_params(), "p") == bern
    assert FaultConfig().to_params() == {}
    with pytest.raises(ConfigError) as err:
        FaultConfig(loss=GilbertElliottLoss(0.1, 0.1, start_bad=True)).to_params()
    assert err.value.field == "loss.start_bad"


@pytest.mark.parametrize("cfg, field", [
    ({"loss": 1.5}, "faults.backward.loss"),
    ({"loss": -0.1}, "faults.backward.loss"),
    ({"loss": True}, "faults.backward.loss"),
    ({"loss": "0.1"}, "faults.backward.loss"),
    ({"loss": {"model": "bernoulli", "p": math.nan}}, "faults.backward.loss.p"),
    ({"loss": {"model": "markov"}}, "faults.backward.loss.model"),
    ({"loss": {"model": "gilbert_elliott", "p_gb": 0.1}}, "faults.backward.loss.p_bg"),
    ({"loss": {"model": "gilbert_elliott", "p_gb": 0.0, "p_bg": 0.0}},
     "faults.backward.loss.p_bg"),
    ({"loss": {"model": "gilbert_elliott", "p_gb": 0.1, "p_bg": 0.2, "loss_bad": 2}},
     "faults.backward.loss.loss_bad"),
    ({"loss": {"model": "bernoulli", "p": 0.1, "q": 1}}, "faults.backward.loss.q"),
    ({"jitter": -0.01}, "faults.backward.jitter"),
    ({"jitter": {"std": 0.01}}, "faults.backward.jitter.max"),
    ({"jitter": {"max": 0.01, "std": math.inf}}, "faults.backward.jitter.std"),
    ({"spikes": [[1.0, 0.5, 2.0]]}, "faults.backward.spikes[0].end"),
    ({"spikes": [[1.0, 2.0, -1.0]]}, "faults.backward.spikes[0].extra"),
    ({"spikes": [[1.0, 2.0]]}, "faults.backward.spikes[0]"),
    ({"spikes": {"start": 1}}, "faults.backward.spikes"),
    ({"silence": [{"start": 1.0}]}, "faults.backward.silence[0].end"),
    ({"silence": [{"start": 1.0, "end": 2.0, "x": 0}]}, "faults.backward.silence[0].x"),
    ({"silence": [[2.0, 2.0]]}, "faults.backward.silence[0].end"),
    ({"lossy": 0.1}, "faults.backward.lossy"),
    ([0.1], "faults.backward"),
])
def test_mapping_validation_names_the_field(cfg, field):
    with pytest.raises(ConfigError) as err:
        stream_faults_from_config(cfg, "faults.backward")
    assert err.value.field == field, str(err.value)
    assert "expected" in str(err.value)


def test_link_config_validation():
    with pytest.raises(ConfigError) as err:
        link_faults_from_config({"sideways": {}}, "nodes[2].faults")
    assert err.value.field == "nodes[2].faults.sideways"
    with pytest.raises(ConfigError) as err:
        link_faults_from_config({"forward": {"loss": 2}}, "nodes[2].faults")
    assert err.value.field == "nodes[2].faults.forward.loss"


@pytest.mark.parametrize("values, key", [
    ({"loss": 1.5}, "loss"),
    ({"ge": [0.1]}, "ge"),
    ({"ge": [0.1, 0.2, 0.3]}, "ge"),
    ({"ge": [0.1, 1.2]}, "ge"),
    ({"ge": [0.0, 0.0]}, "ge"),
    ({"ge": [0.1, 0.2], "loss": 0.1}, "ge"),
    ({"jitter": -1.0}, "jitter"),
    ({"jitter_std": math.nan}, "jitter_std"),
    ({"spikes": [1.0, 2.0]}, "spikes"),
    ({"spikes": [2.0, 1.0, 0.5]}, "spikes"),
    ({"silence": [1.0, 2.0, 3.0]}, "silence"),
    ({"silence": [1.0, math.inf]}, "silence"),
    ({"bogus": 1.0}, "bogus"),
])
def test_flat_params_validation_names_the_parameter(values, key):
    with pytest.raises(ConfigError) as err:
        stream_faults_from_params(values, "parameter fault.n1.forward")
    assert err.value.field == f"parameter fault.n1.forward.{key}", str(err.value)


def test_model_constructors_validate():
    with pytest.raises(ConfigError):
        BernoulliLoss(1.01)
    with pytest.raises(ConfigError):
        GilbertElliottLoss(0.1, -0.1)
    with pytest.raises(ConfigError):
        Jitter(-0.001)
    with pytest.raises(ConfigError):
        DelaySpike(0.0, 1.0, math.nan)
    with pytest.raises(ConfigError):
        SilenceWindow(1.0, 0.0)
