"""Perception noise: every mode, the rates, clean values kept, batch == single."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from corpus_tools.core.config import Inventory
from corpus_tools.core.spec import Intent, IntentCodec
from corpus_tools.env.noise import N_NOISE_UNIFORMS, PerceptionNoise

INV = Inventory()
N = 20_000
TYPES = INV.types
FULL = Intent(da="reply-w", type="cup", attribute="red", location="drawer", object="red-cup",
              point_target="shelf", ho_action=None)


# --------------------------------------------------------------------------- perception noise

def noise(**rates) -> PerceptionNoise:
    base = {"ssre": 0.0, "wrong_da": 0.0, "wrong_point": 0.0}
    return PerceptionNoise(INV, **(base | rates), seed=5)


def test_ssre_garbles_speech_not_pointing():
    pn = noise(ssre=1.0)
    outs = [pn(FULL) for _ in range(2000)]
    assert all(o.da != FULL.da and o.da in INV.da_tags for o in outs)
    assert all(o.point_target == FULL.point_target for o in outs)
    for slot in ("type", "attribute", "location"):
        values = [getattr(o, slot) for o in outs]
        assert getattr(FULL, slot) not in values
        assert abs(values.count(None) / len(values) - 0.5) < 0.05  # ssre_drop = 0.5
    for o in outs:  # the object slot follows the garbled type and attribute
        assert o.object == (f"{o.attribute}-{o.type}" if o.type and o.attribute else None)


def test_wrong_da_changes_only_the_da():
    pn = noise(wrong_da=1.0)
    for _ in range(500):
        o = pn(FULL)
        assert o.da != FULL.da and o.da in INV.da_tags
        assert replace(o, da=FULL.da) == FULL


def test_wrong_da_follows_confusion_matrix():
    n = len(INV.da_tags)
    conf = np.zeros((n, n))
    y, ack, ready = (INV.da_tags.index(t) for t in ("reply-y", "acknowledge", "ready"))
    conf[y, ack], conf[y, ready], conf[y, y] = 3.0, 1.0, 100.0  # the diagonal is ignored
    pn = PerceptionNoise(INV, ssre=0.0, wrong_da=1.0, wrong_point=0.0, confusion=conf, seed=6)
    das = [pn(Intent(da="reply-y")).da for _ in range(4000)]
    assert set(das) == {"acknowledge", "ready"}
    assert abs(das.count("acknowledge") / len(das) - 0.75) < 0.03
    assert pn(Intent(da="instruct")).da != "instruct"  # a row without weights: uniform other tag


def test_wrong_pointing_keeps_the_target_kind():
    pn = noise(wrong_point=1.0)
    for _ in range(300):
        o = pn(FULL)
        assert o.point_target in INV.locations and o.point_target != "shelf"
        assert (o.da, o.type, o.location) == (FULL.da, FULL.type, FULL.location)
        p = pn(Intent(point_target="red-cup")).point_target
        assert p in INV.objects and p != "red-cup"


def test_silence_is_never_misheard():
    pn = noise(ssre=1.0, wrong_da=1.0)
    assert all(pn(Intent(ho_action="open")) == Intent(ho_action="open") for _ in range(100))


def test_rates_are_respected_and_clean_kept():
    pn = PerceptionNoise(INV, seed=7)  # the user-study defaults
    results = [pn.corrupt(FULL) for _ in range(N)]
    assert all(clean is FULL for clean, _ in results)
    ssre = [p.type != FULL.type or p.attribute != FULL.attribute or p.location != FULL.location
            for _, p in results]
    rate_ssre = np.mean(ssre)
    heard = [p for (_, p), s in zip(results, ssre) if not s]
    rate_da = np.mean([p.da != FULL.da for p in heard])
    rate_point = np.mean([p.point_target != FULL.point_target for _, p in results])
    assert abs(rate_ssre - 0.064) < 0.01
    assert abs(rate_da - 0.151) < 0.01
    assert abs(rate_point - 0.136) < 0.01


def test_batch_matches_single_for_the_same_uniforms():
    rng = np.random.default_rng(8)
    codec = IntentCodec(INV)
    pn = PerceptionNoise(INV, ssre=0.3, wrong_da=0.3, wrong_point=0.5, seed=9)
    intents = []
    for _ in range(3000):
        t, a = rng.choice(TYPES), rng.choice(INV.attributes)
        point = rng.choice([None, rng.choice(INV.locations), rng.choice(INV.objects)])
        has_speech = rng.random() < 0.8
        intents.append(Intent(da=rng.choice(INV.da_tags) if has_speech else None,
                              type=t if has_speech and rng.random() < 0.6 else None,
                              attribute=a if has_speech and rng.random() < 0.5 else None,
                              location=rng.choice(INV.locations) if has_speech and rng.random() < 0.4 else None,
                              point_target=point, ho_action=rng.choice([None, "open"])))
    intents = [replace(i, object=f"{i.attribute}-{i.type}") if i.type and i.attribute else i for i in intents]
    u = rng.random((len(intents), N_NOISE_UNIFORMS))
    codes = codec.encode_many(intents)
    before = tuple(c.copy() for c in codes)
    batch = codec.decode_many(pn.corrupt_batch(codes, u))
    single = [pn.corrupt_u(i, row.tolist()) for i, row in zip(intents, u)]
    assert batch == single
    assert all(np.array_equal(x, y) for x, y in zip(codes, before))  # input codes untouched
    assert sum(b != i for b, i in zip(batch, intents)) > 500

