"""Each role alone, driven through the protocol of one virtual-clock sample with scripted messages
(runtime/testing.py), no process and no Zenoh: what it publishes, when it waits, what it refuses."""
from __future__ import annotations

import numpy as np
import pytest
from etswarm.agent.host import AgentHost
from etswarm.contracts.events import EventLog
from etswarm.contracts.messages import Actuate, Broadcast, Broadcasts, Delivery, Round, Routed, Sense, Telemetry
from etswarm.contracts.role_config import RoleConfig
from etswarm.contracts.scenario import parse
from etswarm.models.consensus.design import design
from etswarm.netem.role import NetemRole
from etswarm.orchestrator.engines.role_configs import role_configs
from etswarm.plant.linear import zoh
from etswarm.plant.role import PlantRole
from etswarm.runtime.bus import Stopped
from etswarm.runtime.testing import RoleDriver, ScriptedBus

from tests.helpers import small

HOSTS = {"h0": [1, 2], "h1": [3, 4]}


def configs(duration: float = 0.01) -> dict[tuple[str, str], RoleConfig]:
    s = parse(small(duration))
    return {key: c.body for key, c in role_configs(s, design(s), HOSTS, "virtual").items()}


def test_plant_calls_a_round_only_when_broadcasts_were_sent_and_steps_with_the_final_inputs() -> None:
    bus = ScriptedBus("plant", "plant")
    plant = RoleDriver(PlantRole(bus, configs()["plant", "plant"]), bus)
    first = plant.new()
    assert [(key.rsplit("/", 1)[-1], type(m)) for key, m, _ in first] == [("h0", Sense), ("h1", Sense), ("telemetry", Telemetry)]
    x0 = {i: first[0][1].states[i] for i in (1, 2)} | {i: first[1][1].states[i] for i in (3, 4)}
    u = np.array([1.0])
    assert plant.send("actuate", Actuate(0, "h0", {1: u, 2: u}, {1: 1, 2: 1}, False)) == []
    (rnd,) = plant.send("actuate", Actuate(0, "h1", {3: u, 4: u}, {3: 1}, False))
    assert rnd[1] == Round(0, {"h0": 2, "h1": 1}) and rnd[2] == "barrier"
    assert plant.send("routed", Routed(0, {2: 1, 4: 2})) == []  # waits for the final inputs of h0 and h1
    final = np.array([-2.0])
    assert plant.send("actuate", Actuate(0, "h0", {1: final, 2: final}, {}, True)) == []
    out = plant.send("actuate", Actuate(0, "h1", {3: final, 4: final}, {}, True))
    sense = [m for _, m, _ in out if isinstance(m, Sense)]
    assert [m.sample for m in sense] == [1, 1]
    Ad, Bd = zoh(np.array([[1.0, 1.0], [0.0, 1.0]]), np.array([[0.0], [1.0]]), 1e-3)
    np.testing.assert_array_equal(sense[0].states[1], Ad @ x0[1] + Bd @ final)  # the final input, not the provisional one
    # a quiet sample: no broadcast, no round, straight to the next sensing
    plant.send("actuate", Actuate(1, "h0", {1: u, 2: u}, {}, False))
    out = plant.send("actuate", Actuate(1, "h1", {3: u, 4: u}, {}, False))
    assert [type(m) for _, m, _ in out][:2] == [Sense, Sense] and all(not isinstance(m, Round) for _, m, _ in out)
    with pytest.raises(Stopped, match="actuate message of sample 7 from host h0 while at sample 2"):
        plant.send("actuate", Actuate(7, "h0", {}, {}, False))


def test_plant_ends_with_end_markers_to_every_host_and_netem() -> None:
    bus = ScriptedBus("plant", "plant")
    plant = RoleDriver(PlantRole(bus, configs(0.002)["plant", "plant"]), bus)
    for k in range(2):
        for h, ids in HOSTS.items():
            plant.send("actuate", Actuate(k, h, {i: np.zeros(1) for i in ids}, {}, False))
    assert plant.done
    ends = [(key.rsplit("/", 1)[-1], m) for key, m, cat in bus.puts if cat == "barrier"]
    assert ends == [("h0", Sense(2, {}, {})), ("h1", Sense(2, {}, {})), ("round", Round(2, {}))]
    assert bus.published["sensing"] == 4 and bus.published["telemetry"] == 3  # samples 0, 1 and the final state


def test_host_sends_a_provisional_input_then_a_final_one_after_its_deliveries() -> None:
    bus = ScriptedBus("agent", "h0")
    host = RoleDriver(AgentHost(bus, configs()["agent", "h0"]), bus)
    assert host.new() == []  # waits for the plant
    x = {1: np.array([10.0, 2.0]), 2: np.array([3.0, 7.0])}
    out = host.send("sense", Sense(0, x, {0: np.array([1.0, 1.0])}))
    (sent,) = [(key, m) for key, m, _ in out if isinstance(m, Broadcasts)]  # all of its broadcasts of the sample in one message
    assert sent[0].endswith("/msg/h0") and [b.sender for b in sent[1].items] == [1, 2]  # every follower broadcasts at t = 0
    (provisional,) = [m for _, m, _ in out if isinstance(m, Actuate)]
    assert provisional.counts == {1: 1, 2: 1} and not provisional.final
    other = Broadcast(4, 0, 0, "initial", np.array([6.0, 5.0]))
    out = host.send("routed", Routed(0, {1: 1}, (), (Delivery(1, 0, other),)))  # its marker, with agent 1's delivery
    (final,) = [m for _, m, _ in out]
    assert final.final and final.sample == 0 and not np.array_equal(final.inputs[1], provisional.inputs[1])
    assert set(final.inputs) == {1}  # agent 2's provisional input stands: its estimates did not change


def test_host_goes_on_when_the_plant_senses_the_next_sample_first() -> None:
    """No marker for these agents at k: the plant's sensing of k+1 ends sample k for them."""
    bus = ScriptedBus("agent", "h0")
    host = RoleDriver(AgentHost(bus, configs()["agent", "h0"]), bus)
    x = {1: np.array([10.0, 2.0]), 2: np.array([3.0, 7.0])}
    host.send("sense", Sense(0, x, {0: np.array([1.0, 1.0])}))
    out = host.send("sense", Sense(1, x, {0: np.array([1.0, 1.0])}))
    assert [m.sample for _, m, _ in out if isinstance(m, Actuate)] == [1]
    with pytest.raises(Stopped, match="host h0: unexpected .sense. at sample 1"):  # not k + 1: a protocol error
        host.send("sense", Sense(5, x, {}))


def test_netem_takes_one_batch_per_host_and_sample_and_records_only_what_it_routes() -> None:
    """A second batch of a host for one sample, a batch of a sample already routed, a batch for a sample
    never routed: dropped and counted or never noted; the record of events holds what was routed."""
    bus = ScriptedBus("netem", "netem")
    netem = RoleDriver(NetemRole(bus, configs()["netem", "netem"]), bus)
    x = np.array([1.0, 2.0])
    netem.send("bcast", Broadcasts(0, "h0", (Broadcast(1, 0, 0, "initial", x),)))
    netem.send("bcast", Broadcasts(0, "h0", (Broadcast(2, 0, 0, "initial", x),)))  # a second batch of h0 at 0: dropped
    netem.send("bcast", Broadcasts(7, "h1", (Broadcast(3, 7, 5, "trigger", x),)))  # a sample no round is called for
    out = netem.send("round", Round(0, {"h0": 1}))
    assert [d.broadcast.sender for _, m, _ in out for d in m.deliveries] == [1, 1]
    netem.send("bcast", Broadcasts(0, "h1", (Broadcast(3, 0, 0, "initial", x),)))  # of a routed sample: dropped
    assert bus.decode_errors == {"msg/h0": 1, "msg/h1": 1}
    netem.send("round", Round(10, {}))
    assert list(EventLog.unpacked(netem.role.report().events)) == [(0, 1, "initial", 0)]


def test_netem_routes_a_round_once_its_broadcasts_are_in_whatever_their_order() -> None:
    bus = ScriptedBus("netem", "netem")
    netem = RoleDriver(NetemRole(bus, configs()["netem", "netem"]), bus)
    b1 = Broadcast(1, 0, 0, "initial", np.array([10.0, 2.0]))
    assert netem.send("bcast", Broadcasts(0, "h0", (b1,))) == []  # before its round marker
    assert netem.send("round", Round(0, {"h0": 1, "h1": 1})) == []  # one more to come
    out = netem.send("bcast", Broadcasts(0, "h1", (Broadcast(3, 0, 0, "initial", np.array([3.0, 7.0])),)))
    deliveries = [(key.rsplit("/", 1)[-1], d.receiver, d.broadcast.sender) for key, m, _ in out for d in m.deliveries]
    assert deliveries == [("h0", 2, 1), ("h1", 4, 1)]  # edges 1-2, 1-4 of 4.4.1 (3 has no follower neighbour), a marker per host
    assert [cat for _, _, cat in out] == ["inter_agent", "inter_agent", "barrier"]
    assert out[-1][1] == Routed(0, {2: 1, 4: 1}, ())  # the plant's marker, with the counts only
    assert netem.send("round", Round(0, {})) == [] and bus.decode_errors == {"round": 1}  # a copy of a routed round: dropped, counted
    netem.send("round", Round(10, {}))  # the end marker
    assert netem.done and list(EventLog.unpacked(netem.role.report().events)) == [(0, 1, "initial", 0), (0, 3, "initial", 0)]


def test_netem_routes_a_sample_every_host_broadcast_in_before_its_round() -> None:
    """Every host's batch of the sample after the last routed is in: that is all of its broadcasts, so it
    is routed at once (a later sample's waits for its round); the plant's round that follows is taken without a word when its counts are what
    was routed, and counted as a forged copy when they are not."""
    bus = ScriptedBus("netem", "netem")
    netem = RoleDriver(NetemRole(bus, configs()["netem", "netem"]), bus)
    assert netem.send("bcast", Broadcasts(0, "h0", (Broadcast(1, 0, 0, "initial", np.array([10.0, 2.0])),))) == []
    out = netem.send("bcast", Broadcasts(0, "h1", (Broadcast(3, 0, 0, "initial", np.array([3.0, 7.0])),)))  # the last host's batch
    assert [(key.rsplit("/", 1)[-1], d.receiver, d.broadcast.sender) for key, m, _ in out for d in m.deliveries] == [("h0", 2, 1), ("h1", 4, 1)]
    assert out[-1][1] == Routed(0, {2: 1, 4: 1}, ())
    assert netem.send("round", Round(0, {"h0": 1, "h1": 1})) == [] and not bus.decode_errors  # its round, after it: taken
    # sample 1: only h0 broadcasts, so the round says when its broadcasts are in
    assert netem.send("bcast", Broadcasts(1, "h0", (Broadcast(2, 1, 0, "trigger", np.array([1.0, 1.0])),))) == []
    out = netem.send("round", Round(1, {"h0": 1}))
    assert [(key.rsplit("/", 1)[-1], m.sample) for key, m, _ in out] == [("h0", 1), ("routed", 1)]  # agent 2's neighbour 1, the marker
    # sample 2 routed early; a round of it with other counts is not the plant's
    netem.send("bcast", Broadcasts(2, "h0", (Broadcast(1, 2, 1, "trigger", np.array([1.0, 1.0])),)))
    assert [m.sample for _, m, _ in netem.send("bcast", Broadcasts(2, "h1", (Broadcast(3, 2, 1, "trigger", np.array([1.0, 1.0])),)))] == [2, 2, 2]
    assert netem.send("round", Round(2, {"h0": 5})) == [] and bus.decode_errors == {"round": 1}
    # every host's batch of a later sample (3 and 4 quiet, not routed): it waits for its round
    assert netem.send("bcast", Broadcasts(5, "h0", (Broadcast(1, 5, 2, "trigger", np.array([1.0, 1.0])),))) == []
    assert netem.send("bcast", Broadcasts(5, "h1", (Broadcast(3, 5, 2, "trigger", np.array([1.0, 1.0])),))) == []
    assert [m.sample for _, m, _ in netem.send("round", Round(5, {"h0": 1, "h1": 1}))] == [5, 5, 5]
    netem.send("round", Round(10, {}))  # the end marker
    assert netem.done


def test_the_plant_takes_netems_marker_before_it_calls_the_round() -> None:
    """netem routed sample 0 as soon as both hosts' broadcasts were in: its marker reaches the plant
    before the last provisional input; the plant still calls the round (netem checks it) and steps."""
    bus = ScriptedBus("plant", "plant")
    plant = RoleDriver(PlantRole(bus, configs()["plant", "plant"]), bus)
    plant.new()
    u = np.array([1.0])
    assert plant.send("actuate", Actuate(0, "h0", {1: u, 2: u}, {1: 1}, False)) == []
    assert plant.send("routed", Routed(0, {2: 1})) == []  # early: h1's provisional input is still to come
    (rnd,) = plant.send("actuate", Actuate(0, "h1", {3: u, 4: u}, {3: 1}, False))
    assert rnd[1] == Round(0, {"h0": 1, "h1": 1})
    out = plant.send("actuate", Actuate(0, "h0", {1: u, 2: u}, {}, True))  # h0's agents got deliveries; h1's did not
    assert [m.sample for _, m, _ in out if isinstance(m, Sense)] == [1, 1]
    with pytest.raises(Stopped, match="two markers of sample 1"):
        plant.send("routed", Routed(1, {}))
        plant.send("routed", Routed(1, {}))


def test_a_roles_configuration_is_typed_and_every_field_checked() -> None:
    """contracts/role_config.py: the Config message round-trips through the codec, and a body off the
    wire that is wrong is a DecodeError naming its field, the value and what is expected."""
    import dataclasses

    import msgpack
    import pytest
    from etswarm.contracts import bounded, codec
    from etswarm.contracts.messages import Config

    config = configs()["agent", "h0"]
    assert codec.decode(codec.encode(Config(config, (("plant", "plant"),)))) == Config(config, (("plant", "plant"),))
    assert config.hosts == {"h0": (1, 2), "h1": (3, 4)} and len(config.agents) == 2
    assert config.parsed().followers == (1, 2, 3, 4)
    per_neighbour = dataclasses.replace(config, agents=({"w": {2: 0.5, 3: 0.25}},))  # an agent's map by neighbour id travels
    assert codec.decode(codec.encode(Config(per_neighbour))) == Config(per_neighbour)
    body = bounded.dump(config)
    for change, words in (({"scenario": [1]}, "configuration.scenario: expected a map"),
                          ({"scenario": {"netem": {"x": {1: 2}}}}, "configuration.scenario['netem']['x']: expected plain data"),
                          ({"agents": [{"w": {2**40: 1.0}}]}, "configuration.agents[0]['w']: expected plain data"),
                          ({"clock": "sundial"}, "configuration.clock: expected one of virtual, wall, event"),
                          ({"hosts": {"h0": [1, -2]}}, "configuration.hosts['h0'][1]: expected an integer >= 0 and below 2147483648"),
                          ({"hosts": {"h 0": [1]}}, "configuration.hosts key: expected a name of letters, digits, '_' or '-'"),
                          ({"token": 5}, "configuration.token: expected a text of at most 256 characters"),
                          ({"agents": [1]}, "configuration.agents[0]: expected a map"),
                          ({"base_dir": 3}, "configuration.base_dir: expected a folder's path"),
                          ({"mood": "fine"}, "configuration: unknown field 'mood'")):
        wire = msgpack.packb({"v": codec.VERSION, "k": "config", "body": {**body, **change}, "await": []}, use_bin_type=True)
        with pytest.raises(codec.DecodeError) as caught:
            codec.decode(wire)
        assert words in str(caught.value), (change, str(caught.value))
