"""The client table of the batching server (idle TTL, LRU eviction only of idle clients, tombstones so
that an expiry is reported), and `prior bench policy` end to end (a server process, clients as
separate Zenoh sessions in client processes)."""

from __future__ import annotations

import json

import pytest

from prior_cli.main import main
from prior_common.client import PolicyError
from services.learner.serving.batching import ClientTable


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def test_client_table_ttl_eviction_and_tombstones():
    clock = Clock()
    table = ClientTable(max_clients=2, ttl_s=10.0, evict_idle_s=1.0, clock=clock)
    table.admit("a", 1, "state-a")
    clock.t += 0.5
    table.admit("b", 1, "state-b")
    with pytest.raises(PolicyError) as full:  # both active within evict_idle_s: nobody is pushed out
        table.admit("c", 1, "state-c")
    assert full.value.code == "busy" and len(table) == 2
    clock.t += 0.6  # a idle 1.1 s, b 0.6 s
    table.touch("b")
    table.admit("c", 1, "state-c")
    assert "a" not in table and "evicted" in table.gone["a"] and table.evicted == 1
    assert table.active(clock(), within_s=1.0) == 2
    clock.t += 10.5
    table.sweep()
    assert len(table) == 0 and "idle for 10.5 s" in table.gone["b"] and table.expired == 2
    table.admit("b", 2, "again")  # starting over clears its tombstone
    assert "b" not in table.gone and table.get("b").num_robots == 2
    assert table.release("b") and not table.release("b")


@pytest.mark.slow  # a server process and two client processes start (≈ 15 s idle, a minute on a busy CPU)
def test_bench_policy_prints_one_json_object(capsys):
    assert main(["bench", "policy", "--clients", "2", "--seconds", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("p50_ms", "p99_ms", "queries_per_s", "robots_per_s", "batch_mean", "profile"):
        assert key in out
    assert out["clients"] == 2 and out["queries"] > 0 and out["errors"] == 0 and out["batch_mean"] >= 1.0
    assert out["p99_ms"] >= out["p50_ms"] > 0 and out["backend"] == "torch" and out["checkpoint"] == "flat-blind"
    assert {"forward_ms", "server_decode_ms", "reply_ms", "zenoh_and_scheduling_ms"} <= out["profile"].keys()
