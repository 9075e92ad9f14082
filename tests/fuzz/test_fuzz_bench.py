"""`prior bench fuzz`, short, on real processes (router, sim server, policy server, viewer and a browser
stand-in): hostile messages to every queryable and subscriber with valid clients beside them."""

from __future__ import annotations

import pytest

from prior_cli.fuzz import run_fuzz

pytestmark = pytest.mark.slow  # five real processes (≈ 1–3 min on a loaded 2-core machine)


@pytest.fixture(scope="module")
def result():
    return run_fuzz(seconds=15, seed=1, envs=2, min_messages=500, marker_every_s=4.0)


def test_no_process_crashed_or_stopped_answering(result):
    assert result["crashes"] == 0, (result["exits"], result["logs_findings"])
    assert result["hangs"] == 0, result["targets"]
    assert not result["failures"], result["failures"]
    for name in ("router", "sim_server", "policy_server", "viewer"):
        assert result["exits"][name]["alive_at_end"], name


def test_every_hostile_query_got_one_well_formed_answer(result):
    assert result["messages_sent"] >= 500
    for name in ("sim_info", "sim_reset", "sim_step", "policy_act", "policy_info"):
        t = result["targets"][name]
        assert t["sent"] > 0 and t["no_reply"] == 0 and t.get("multiple_replies", 0) == 0, (name, t)
        assert "malformed" not in t.get("codes", {}) and "internal" not in t.get("codes", {}), (name, t)
        assert t["validator_disagrees"] == 0, (name, t)
        # a validator that raised something else than ProtocolError (seen once in policy_act, not reproduced
        # offline in 80,000 messages): the server still answers it, `invalid` (above: no_reply 0, no
        # "internal"); the JSON names the exception for the next look
        assert "internal" not in t.get("codes", {}), (name, t.get("validator_exceptions"))
        assert t["max_error_reply_bytes"] < 4096, (name, t)  # no hostile payload quoted back whole
    assert result["targets"]["sim_reset"]["ok"] == 0  # a valid reset is never sent; every other one is refused
    assert result["errors_answered"] > result["messages_sent"] // 4
    for name in ("sim_select", "learner_status", "learner_estimates", "episodes"):
        assert result["targets"][name]["sent"] > 0, name


def test_the_valid_clients_replies_stayed_correct(result):
    valid = result["valid"]
    sim, policy = valid["sim"], valid["policy"]
    assert sim["steps"] > 0 and sim["equal_to_clean_run"] == sim["steps"] == sim["well_formed"], sim
    assert sim["selects"] > 0 and sim["selects_applied"] == sim["selects"], sim
    assert policy["calls"] > 0 and policy["within_1e-5"] == policy["calls"] and policy["errors"] == 0, policy
    markers = valid["viewer_markers"]
    assert markers["published"] > 0 and markers["shown"] == markers["published"], markers
    assert valid["after_the_run"] == {"sim": "answers", "policy": "answers", "viewer_marker": True}
    assert result["valid_all_correct"]
    assert result["viewer_http"] == 200


def test_server_memory_stays_bounded(result):
    """The viewer is left out: it keeps the payload of every server id it ever heard (see test_viewer_memory.py)."""
    bound = result["rss_bound_mb"]["peak_growth"]
    for name in ("router", "sim_server", "policy_server"):
        assert result["rss"][name]["peak_growth_mb"] < bound, (name, result["rss"][name])
