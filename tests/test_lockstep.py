"""Lock-step fusion's rules as pure functions (dtem.mesh.node.sync), without a
transport: which lists an input waits for, which it applies, in which order."""

from __future__ import annotations

from collections import deque

from dtem import wire as w
from dtem.mesh import keys
from dtem.mesh.node.sync import Received, Remote, count_list, ready, take_lists


def _list(mod: str, seq: int, t: float) -> Remote:
    return Remote(w.RemoteList(mod, "z" + mod, seq, t, 1, 0.0, ()), None)


def test_an_input_waits_for_the_named_counts_of_the_other_modalities() -> None:
    got: Received = {"b": ("zb", 2)}
    assert ready(None, "a", got) and ready({}, "a", got)
    assert ready({"b": 2}, "a", got)
    assert not ready({"b": 3}, "a", got)
    assert not ready({"b": 0, "c": 1}, "a", got)  # nothing of c yet
    assert ready({"a": 99, "b": 1}, "a", got)  # its own count is not waited for


def test_a_restarted_sender_numbers_from_zero_again() -> None:
    got: Received = {}
    assert count_list(got, "b", "zb", 0) == 0
    assert count_list(got, "b", "zb", 1) == 1
    assert count_list(got, "b", "zb", 5) == 2  # 3 lists lost: the node logs it
    assert got["b"] == ("zb", 6)
    assert count_list(got, "b", "zb2", 0) == 0  # another zid: a new numbering
    assert got["b"] == ("zb2", 1)


def test_exactly_the_named_lists_are_applied_in_time_then_modality_order() -> None:
    bufs = {
        "b": deque([_list("b", 0, 2.0), _list("b", 1, 3.0), _list("b", 2, 4.0)]),
        "c": deque([_list("c", 0, 2.0), _list("c", 1, 5.0)]),
        "d": deque([_list("d", 0, 1.0)]),
    }
    batch, synced = take_lists(bufs, {"b": 2, "c": 1}, set())
    assert [(r.msg.modality, r.msg.seq) for r in batch] == [("d", 0), ("b", 0), ("c", 0), ("b", 1)]
    assert synced == {"b", "c"}
    assert [r.msg.seq for r in bufs["b"]] == [2] and [r.msg.seq for r in bufs["c"]] == [1]
    assert not bufs["d"]  # not named: everything it had


def test_when_idle_the_lock_step_modalities_wait_for_their_next_input() -> None:
    bufs = {"b": deque([_list("b", 0, 1.0)]), "c": deque([_list("c", 0, 1.5)])}
    batch, synced = take_lists(bufs, None, {"b"}, idle=True)
    assert [r.msg.modality for r in batch] == ["c"] and synced == {"b"}
    assert len(bufs["b"]) == 1
    batch, synced = take_lists(bufs, None, synced)  # an input without sync takes all
    assert [r.msg.modality for r in batch] == ["b"]


def test_a_node_behind_on_its_inputs_applies_lists_in_the_order_they_came() -> None:
    """Lists are taken from the inbox at once, inputs wait in the queue: an
    input takes only the lists that may have come before it (``after`` the
    last time the inbox was seen empty, earlier than its arrival)."""

    def came(mod: str, seq: int, after: float) -> Remote:
        r = _list(mod, seq, float(seq))
        r.after = after
        return r

    bufs = {"b": deque([came("b", 0, 1.0), came("b", 1, 2.0), came("b", 2, 3.0)])}
    batch, _ = take_lists(bufs, None, set(), arrived=2.5)  # the input came at 2.5
    assert [r.msg.seq for r in batch] == [0, 1] and [r.msg.seq for r in bufs["b"]] == [2]
    batch, _ = take_lists(bufs, None, set(), arrived=3.0)  # taken at 3.0: it came after
    assert not batch
    batch, _ = take_lists(bufs, {"b": 3}, set(), arrived=0.0)  # lock-step: the counts decide
    assert [r.msg.seq for r in batch] == [2]


def test_liveliness_keys_are_read_by_the_key_helpers() -> None:
    tok = keys.node_token("m", "laser", "abc")
    assert keys.node_of(tok) == ("laser", "abc")
    assert keys.node_of(keys.store_token("m", "abc")) is None
    assert keys.store_of(keys.store_token("m", "abc")) == "abc"
    assert keys.store_of(tok) is None
    assert keys.node_of(keys.activity("m", "laser")) is None
    assert keys.output_of(keys.activity("m", "laser")) == ("laser", "activity")
    assert keys.output_of(keys.stored_map("m", "laser")) is None
    assert keys.output_of(tok) is None and keys.output_of(keys.live_map("m", "a")) == ("a", "map")
