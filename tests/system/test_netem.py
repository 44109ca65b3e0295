"""The network emulator (:mod:`bilateral.live.netem`): the statistics of its link model
against their closed forms, its determinism, and the UDP relay on loopback."""

from __future__ import annotations

import socket
import time

import numpy as np
import pytest

from bilateral.live.netem import Bernoulli, GilbertElliott, LinkEmulator, LinkModel, UdpRelay, parse_address
from bilateral.model.channel import SinusoidDelay

N = 20000


def _fates(model, seed=1, n=N, rate=1000.0):
    link = LinkEmulator(model, seed)
    return [link.deliveries(k / rate) for k in range(n)], link


def test_delay_follows_the_profile_at_the_send_time():
    profile = SinusoidDelay(0.1, 0.1, 1.0)
    fates, _ = _fates(LinkModel(delay=profile), n=5000)
    sent = np.arange(5000) / 1000.0
    arrive = np.array([f[0] for f in fates])
    assert np.allclose(arrive - sent, 0.1 + 0.1 * np.sin(sent), atol=1e-12)


def test_gamma_jitter_has_its_mean_and_variance():
    model = LinkModel(jitter_shift=0.002, jitter_shape=2.0, jitter_scale=0.005)
    fates, _ = _fates(model, rate=1.0)  # a packet a second: the FIFO never holds one behind another
    jitter = np.array([f[0] for f in fates]) - np.arange(N) / 1.0
    assert jitter.min() >= 0.002
    # mean shift + k theta = 12 ms, variance k theta^2 = 5e-5 s^2; 4 standard errors
    assert abs(jitter.mean() - 0.012) < 4 * np.sqrt(5e-5 / N)
    assert abs(jitter.var() - 5e-5) < 0.05 * 5e-5


def test_bernoulli_loss_rate():
    fates, link = _fates(LinkModel(loss=Bernoulli(0.05)))
    lost = sum(1 for f in fates if not f)
    assert abs(lost / N - 0.05) < 4 * np.sqrt(0.05 * 0.95 / N)
    assert link.counts["lost"] == lost


@pytest.mark.slow
def test_gilbert_elliott_bursts_are_geometric_with_the_stated_mean():
    ge = GilbertElliott(p_gb=0.01, p_bg=0.25)
    fates, _ = _fates(LinkModel(loss=ge), n=200000)
    lost = np.array([not f for f in fates])
    assert abs(lost.mean() - ge.mean_loss) < 0.15 * ge.mean_loss
    # burst lengths: geometric with mean 1 / p_bg = 4
    edges = np.flatnonzero(np.diff(np.concatenate([[0], lost.astype(int), [0]])))
    bursts = edges[1::2] - edges[::2]
    assert abs(bursts.mean() - 4.0) < 0.3
    assert abs(np.mean(bursts >= 5) - ge.burst_probability(5)) < 0.03


def test_duplication_and_reordering():
    model = LinkModel(delay=SinusoidDelay(0.05, 0.0, 0.0), duplicate=0.1, reorder=0.2, reorder_delay=0.01)
    fates, link = _fates(model)
    assert abs(sum(len(f) == 2 for f in fates) / N - 0.1) < 0.01
    arrivals = np.array([f[0] for f in fates])
    overtaken = np.mean(np.diff(arrivals) < 0)
    assert 0.1 < overtaken < 0.25  # a held packet is overtaken by the next ones
    assert link.counts["reordered"] > 0.15 * N


@pytest.mark.slow
@pytest.mark.parametrize("delay", [SinusoidDelay(0.1, 0.1, 1.0), SinusoidDelay(0.1, 0.09, 9.0)])
def test_without_reordering_nothing_arrives_out_of_order(delay):
    # 1 kHz with 5 ms gamma jitter on a delay falling at up to 0.81 s/s: each packet's own draw
    # would let ~40 % overtake an earlier one; the FIFO keeps the order and only delays them
    model = LinkModel(delay=delay, jitter_shape=2.0, jitter_scale=0.0025, duplicate=0.05)
    fates, link = _fates(model)
    assert link.counts["reordered"] == 0
    arrivals = np.concatenate([f for f in fates if f])
    assert np.all(np.diff(arrivals) >= 0.0)
    sent = np.arange(N) / 1000.0
    first = np.array([f[0] for f in fates])
    assert np.all(first >= sent + 0.1 - 0.1 - 1e-12)  # never before the profile's delay allows
    raw = LinkEmulator(model, 1)
    own = np.array([raw._jitter() for _ in range(N)])  # the draws alone, unordered
    assert np.mean(np.diff(sent + np.array([delay.offset + delay.amplitude * np.sin(delay.frequency * t)
                                            for t in sent]) + own) < 0) > 0.2


def test_the_same_seed_gives_the_same_fates():
    model = LinkModel(jitter_shape=1.0, jitter_scale=0.003, loss=GilbertElliott(0.02, 0.3), duplicate=0.05)
    a, _ = _fates(model, seed=7, n=3000)
    b, _ = _fates(model, seed=7, n=3000)
    c, _ = _fates(model, seed=8, n=3000)
    assert a == b and a != c


def test_bad_model_values_name_the_field():
    with pytest.raises(ValueError, match=r"duplicate = 1\.5: expected a probability"):
        LinkModel(duplicate=1.5)
    with pytest.raises(ValueError, match=r"jitter_shift = -0\.001"):
        LinkModel(jitter_shift=-0.001)
    with pytest.raises(ValueError, match="expected HOST:PORT"):
        parse_address("localhost")


@pytest.mark.slow
def test_relay_delays_both_directions_on_loopback():
    local = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    remote = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    local.bind(("127.0.0.1", 0))
    remote.bind(("127.0.0.1", 0))
    for s in (local, remote):
        s.settimeout(2.0)
    relay = UdpRelay(local.getsockname(), remote.getsockname(), ("127.0.0.1", 0), ("127.0.0.1", 0),
                     LinkModel(delay=SinusoidDelay(0.03, 0.0, 0.0)), LinkModel(delay=SinusoidDelay(0.06, 0.0, 0.0)))
    to_remote, to_local = relay.addresses
    relay.start()
    try:
        for direction, (src, dst, via, delay) in enumerate(((local, remote, to_remote, 0.03),
                                                            (remote, local, to_local, 0.06))):
            lags = []
            for k in range(9):
                t = time.monotonic()
                src.sendto(b"packet %d %d" % (direction, k), via)
                data, sender = dst.recvfrom(100)
                lags.append(time.monotonic() - t)
                assert data == b"packet %d %d" % (direction, k)
                assert sender == (to_local if direction == 0 else to_remote)
            # never early; the typical packet within a few ms of the emulated delay. A single packet
            # may be held ~0.1 s by a stalled thread on a loaded CI machine (seen once: 0.134 s), so
            # the bound is on the median, and the wrong delay (0.06 for 0.03) still fails it
            lags.sort()
            assert delay - 1e-3 <= lags[0] and lags[len(lags) // 2] < delay + 0.01, lags
    finally:
        relay.stop()
        local.close()
        remote.close()
    assert relay.forward.counts["delivered"] == 9 and relay.backward.counts["delivered"] == 9


@pytest.mark.slow
def test_the_netem_command_relays_with_the_scenarios_delays(capsys):
    import threading

    from bilateral.cli import main

    local = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    remote = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    local.bind(("127.0.0.1", 0))
    remote.bind(("127.0.0.1", 0))
    remote.settimeout(3.0)
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    (lh, lp), (rh, rp) = local.getsockname(), remote.getsockname()
    args = ["netem", "paper-s1", "--local", f"{lh}:{lp}", "--remote", f"{rh}:{rp}",
            "--bind-local", f"127.0.0.1:{port}", "--bind-remote", "127.0.0.1:0", "--duration", "1.5"]
    codes = []
    thread = threading.Thread(target=lambda: codes.append(main(args)))
    thread.start()
    time.sleep(0.3)
    t = time.monotonic()
    local.sendto(b"hello", ("127.0.0.1", port))
    data, _ = remote.recvfrom(100)
    lag = time.monotonic() - t
    thread.join()
    local.close()
    remote.close()
    # paper-s1's forward delay 0.1 + 0.1 sin t at t ~ 0.3 s (the relay's clock): ~0.13 s; it is
    # >= 0.1 s at every t (never early), and the upper bound leaves a loaded machine 0.1 s of stall
    assert data == b"hello" and 0.1 < lag < 0.3
    assert codes == [0]
    out = capsys.readouterr().out
    assert "forward: delivered 1, sent 1" in out


def test_the_netem_command_refuses_a_bad_address(capsys):
    from bilateral.cli import main

    assert main(["netem", "paper-s1", "--local", "nowhere", "--remote", "127.0.0.1:1"]) == 64
    assert "expected HOST:PORT" in capsys.readouterr().err


NET = {"kind": "network", "delay": {"kind": "constant", "value": 0.05}}


def _network_scenario(**network):
    from bilateral.config.scenario import load_scenario

    changes = {"duration": 6.0, "channel.forward": NET, "channel.backward": NET}
    changes |= {f"network.{k}": v for k, v in network.items()}
    return load_scenario("paper-s1").with_changes(changes)


def test_the_network_channel_is_the_delay_plus_the_held_packets_age():
    sc = _network_scenario(rate=100.0)
    d = sc.forward
    t = np.linspace(0.0, 6.0, 60001)
    from bilateral.model.channel import evaluate_delay

    v = evaluate_delay(d, t)
    sent = t - v
    assert np.all(np.diff(sent) >= -1e-12)  # the delayed time never goes back
    late = t >= 0.05 + 0.01  # after the first packet: the 50 ms network delay plus an age < 10 ms
    assert np.all(v[late] >= 0.05 - 1e-12) and np.all(v[late] <= 0.06 + 1e-12)
    assert abs(d.bounds(6.0).maximum - 0.06) < 1e-9
    bound, how = d.model_bound(6.0)
    assert bound == pytest.approx(0.06) and how == "deterministic"
    # the steps land on every arrival (a drop of the sawtooth)
    from bilateral.sim.plan import adaptive_knots

    knots = adaptive_knots(sc)
    arrivals = np.arange(0, 596) * 0.01 + 0.05
    assert np.all(np.min(np.abs(knots[:, None] - arrivals[None, :]), axis=0) < 1e-9)


def test_losses_lengthen_the_held_age_and_the_model_bound_covers_them():
    sc = _network_scenario(loss={"kind": "gilbert-elliott", "p_gb": 0.02, "p_bg": 0.3}, jitter_shape=2.0,
                           jitter_scale=0.002)
    realised = sc.forward.bounds(6.0).maximum
    bound, how = sc.forward.model_bound(6.0)
    assert 0.06 < realised <= bound
    assert "burst" in how and "probability" in how


@pytest.mark.slow
def test_the_offline_network_channel_round_trips_and_runs():
    from bilateral.config.scenario import parse_scenario, scenario_to_dict
    from bilateral.sim.run import simulate

    sc = _network_scenario(loss={"kind": "bernoulli", "p": 0.05})
    assert parse_scenario(scenario_to_dict(sc)) == sc
    assert sc.forward.seed != sc.backward.seed
    res = simulate(sc, progress=False)
    assert res.status == "finished"
    plain = simulate(sc.with_changes({"channel.forward": {"kind": "constant", "value": 0.05},
                                      "channel.backward": {"kind": "constant", "value": 0.05}}), progress=False)
    # 5 % loss at 1 kHz adds ~1 ms of age: the runs stay within a millimetre
    dx = np.abs(res.trajectory.positions("local") - plain.trajectory.positions("local")).max()
    assert 1e-6 < dx < 1e-3


def test_the_certificate_uses_the_model_bound_of_a_lossy_network():
    from bilateral.analysis.stability import certify

    sc = _network_scenario(loss={"kind": "bernoulli", "p": 0.05})
    cert = certify(sc)
    bound, _ = sc.forward.model_bound(6.0)
    # 0.05 s + (L + 1) / 1000 Hz with L the longest burst but for probability <= 1e-6:
    # P(burst > L) = p^L, 0.05^5 = 3e-7 (0.05^4 = 6e-6)
    assert bound == pytest.approx(0.05 + (5 + 1) / 1000.0)
    assert cert.round_trip_delay == pytest.approx(2 * bound)
    assert "packet network" in cert.quantities["delay_method"]["forward"]
    assert "burst 5" in cert.quantities["delay_method"]["forward"]
