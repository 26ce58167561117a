"""Digests of every Update and snapshot on fixed streams: a refactor of the
kernels (node/dtem/core/graph/) must leave each bit as it was.

The constants were computed on the code before the graph module became a
package (the snapshots' bodies recomputed there when the digest left the
header out); a change of behaviour on purpose must recompute them, and say
why."""

from __future__ import annotations

import hashlib
from collections.abc import Iterable, Iterator

import msgpack
import numpy as np
import pytest

from dtem.core import Learner, Params, Update
from dtem.core.fusion import run_fused
from streams import random_walk_events

N_EVENTS = 60_000


def _digest(updates: Iterable[object], snapshots: Iterable[bytes]) -> tuple[str, str]:
    """Of the Updates, and of the snapshots' bodies: the state, not the header,
    whose parameters change with any default of any modality."""
    hu, hs = hashlib.sha256(), hashlib.sha256()
    for u in updates:
        hu.update(repr(u).encode())
    for b in snapshots:
        hs.update(msgpack.unpackb(b, raw=False)["body"])
    return hu.hexdigest(), hs.hexdigest()


def _events(receptors: int) -> tuple[np.ndarray, ...]:
    """A walk over ``receptors`` places, 10 to a class: the 10 000 one's map
    grows past ``TOUCH_FROM`` (22 459 receptors), so both regimes run."""
    ev = list(random_walk_events(N_EVENTS, places=receptors, per_class=10, seed=11))
    return tuple(np.array(c) for c in zip(*ev, strict=True))


# (updates, snapshot) digests on the code before the split
BATCH = {
    1_000: (
        "e5547ddfbd5fbb432b0a20da9f050f440d324166c634b7b4c5560b7518acf9d5",
        "d0dd8bb58daaecf9b198e00749743c80269372f8f134c2b617ad543085dc5d6e",
    ),
    10_000: (
        "e8555cbe1c375618ec584c7ce42767f1fdfd0a376fb93b6a0901aba0f5d3df25",
        "0921dc340d766ab16e1d2d417a63c7299fff77cfdca90aad87aab58a3e4f41c5",
    ),
}
PER_CALL = {
    1_000: (
        "ad1e9b4dbdef7288c27ccbbb39eab2d00c88d7e8e3ae777ab17b339f39052420",
        "5721f794bea05e71e3b069b09419fe17e88c53d4b7b939ddc22c20ea344e6076",
    ),
    10_000: (
        "d77936bd4f5d62fb837d5aa5fdd6e8ff1813343229a7166a010cbc21ff34993a",
        "b188104c3598ac3900f576d86f32c24eadf61472d76d6dfdc212e7474aa37111",
    ),
}
# fused, by the fusion rule: 0.0 is the rule before the cross-modal veto
# (change 7), whose digests these are from before it; 0.25, its default,
# recorded when it came
FUSED = {
    0.0: (
        "de6eb038d7554de7f90242a5dbab98d2e717db671d65cf0cd38bda8da9af3802",
        "0c3d37a7609ce0a7d94039dd8209b6ba25729adfebb84002f989403070f0cf74",
    ),
    0.25: (
        "c88ed1671e8a1394162c311388ee875dbf086949fa6315035a9a7ee2be7471d4",
        "78b10ea435914c3c28e753634acc73cea9ae36be0c19fa2e032baf4ca0362df5",
    ),
}


@pytest.mark.parametrize("receptors", sorted(BATCH))
def test_batches_give_the_recorded_updates_and_snapshot(receptors: int) -> None:
    t, k, s, pose = _events(receptors)
    lrn = Learner(modality="a")
    ups: list[Update] = []
    for lo in range(0, N_EVENTS, 7_000):  # several batches, the storage growing inside
        b = slice(lo, lo + 7_000)
        ups += lrn.feed_events(t[b], k[b], s[b], pose[b])
    assert _digest(ups, [lrn.to_bytes()]) == BATCH[receptors]


@pytest.mark.parametrize("receptors", sorted(PER_CALL))
def test_single_events_give_the_recorded_updates_and_snapshot(receptors: int) -> None:
    t, k, s, pose = _events(receptors)
    lrn = Learner(modality="a")
    ups: list[object] = []
    for i in range(N_EVENTS):
        if i % 1_000 in (500, 501, 502):
            continue  # missed inputs: the graph anticipates them
        if i % 1_000 == 503:  # a timer before the next input: what is due by then
            while (p := lrn.anticipate(float(t[i]))) is not None:
                ups.append(p)
        ups.append(lrn.feed_event(float(t[i]), int(k[i]), float(s[i]), tuple(pose[i])))
    assert len(ups) > N_EVENTS * 997 // 1_000  # some events were imagined
    assert _digest(ups, [lrn.to_bytes()]) == PER_CALL[receptors]


def _fused_stream(
    n: int = 6_000, seed: int = 3
) -> Iterator[tuple[float, dict[str, np.ndarray], tuple[float, float, float]]]:
    rng = np.random.default_rng(seed)
    protos = rng.uniform(0.5, 9.0, size=(40, 90))
    place = 0
    for i in range(n):
        place = (place + 1) % 40 if rng.random() < 0.3 else place
        x = protos[place] + rng.normal(0.0, 0.05, 90)
        samples = {"a": x[:45].copy()}
        if i % 5:  # b misses samples: its lists arrive late, several at once
            samples["b"] = x[45:].copy()
        yield i * 0.25, samples, (float(place), 0.0, 0.0)


@pytest.mark.parametrize("agreement", sorted(FUSED))
def test_fused_learners_give_the_recorded_updates_and_snapshots(agreement: float) -> None:
    p = Params.model_validate(
        {
            "default_modality": {"preprocess": {"kind": "quantiles", "bins": 18, "max_range": 10}},
            "cross_agreement": agreement,
        }
    )
    lrns = {m: Learner(p, modality=m) for m in "ab"}
    ups = run_fused(lrns, _fused_stream())
    assert all(lr.stats()["cross_edges"] > 0 for lr in lrns.values())
    assert any(u.imagined for m in ups for u in ups[m])  # anticipation ran
    assert any(u.hypotheses and u.created is None for u in ups["a"])  # recognition
    all_ups = [u for m in sorted(ups) for u in ups[m]]
    snaps = [lrns[m].to_bytes() for m in sorted(lrns)]
    assert _digest(all_ups, snaps) == FUSED[agreement]
