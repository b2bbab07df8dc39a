"""The simulation bank on disk: reused for the same protocol, rebuilt for a changed one."""

from __future__ import annotations

import json
import tomllib

import numpy as np
from soclab.analysis.fit import bank_store
from soclab.analysis.fit.bank import SimBank
from soclab.analysis.fit.bank_store import BankStore, default_dir, model_key
from soclab.levels.format import parse_level

#: A short level (a few hundred ticks), so that a bank of it costs a fraction of a second.
SHORT = (
    '[level]\nid = "short"\nlength = 900\n'
    "[walls]\nleft = [[250, 0], [250, 900]]\nright = [[550, 0], [550, 900]]\n"
    "[[obstacles]]\nx = 400\ny = 600\nr = 25\n"
    '[[drift]]\ny0 = 300\ny1 = 500\nstrength = 60\ndirection = "left"\n'
)
POINTS = [(4, 30), (30, 8), None]


def _bank(store, text: str = SHORT, seed: int = 1) -> SimBank:
    level = parse_level(tomllib.loads(text), "short level")
    return SimBank([level.id], 2, seed, level_texts={level.id: text}, store=store)


def test_second_bank_on_the_same_protocol_simulates_nothing_and_gives_the_same_numbers(tmp_path):
    first = _bank(BankStore(tmp_path))
    want = (first.stats(POINTS), first.drift(POINTS), first.parts(POINTS))
    assert first.n_simulated_runs == 3 * 2 and first.n_loaded_points == 0
    assert first.save() == 3
    entries = sorted(p.name for p in tmp_path.iterdir())
    assert len(entries) == 2 and entries[0].endswith(".json") and entries[1].endswith(".npz")
    manifest = json.loads((tmp_path / entries[0]).read_text())
    assert manifest["level_id"] == "short" and manifest["points"] == 3
    assert manifest["model"] == model_key() and manifest["reps"] == 2
    assert manifest["measure"] == {"step_s": 0.01, "min_hold": 6, "significance": 0.5}

    second = _bank(BankStore(tmp_path))
    assert second.n_loaded_points == 3
    got = (second.stats(POINTS), second.drift(POINTS), second.parts(POINTS))
    assert second.n_simulated_runs == 0  # every point read, none simulated
    for a, b in zip(want, got, strict=True):
        np.testing.assert_array_equal(a, b)
    # a new point is simulated, and the entry then holds the old and the new ones
    second.stats([(20, 20)])
    assert second.n_simulated_runs == 2 and second.save() == 1
    assert _bank(BankStore(tmp_path)).n_loaded_points == 4


def test_a_changed_level_model_or_seed_rebuilds_the_bank(tmp_path):
    _bank(BankStore(tmp_path)).stats(POINTS)
    b = _bank(BankStore(tmp_path))
    b.stats(POINTS)
    b.save()
    # a changed level (the obstacle moved): its content hash differs, nothing is read
    moved = _bank(BankStore(tmp_path), SHORT.replace("x = 400", "x = 410"))
    assert moved.n_loaded_points == 0
    moved.stats(POINTS)
    assert moved.n_simulated_runs == 6
    # a changed model version: a new key, nothing is read
    other_model = _bank(BankStore(tmp_path, model="another model version"))
    assert other_model.n_loaded_points == 0
    other_model.stats(POINTS[:1])
    assert other_model.n_simulated_runs == 2
    # other CRN seeds: nothing is read
    assert _bank(BankStore(tmp_path), seed=2).n_loaded_points == 0
    # the unchanged protocol is still read
    assert _bank(BankStore(tmp_path)).n_loaded_points == 3


def test_a_bank_counted_at_another_step_is_not_read(tmp_path, monkeypatch):
    """A bank whose strategy changes were counted at 50 ms steps is not read by a fit
    that counts at the default 10 ms, though the source that computed it is the same."""
    from soclab.analysis import measures

    monkeypatch.setattr(measures, "STEP_S", measures.ACTR_STEP_S)
    at50 = _bank(BankStore(tmp_path))
    counts50 = at50.stats(POINTS)
    at50.save()
    assert _bank(BankStore(tmp_path)).n_loaded_points == 3  # read back at 50 ms
    monkeypatch.undo()
    at10 = _bank(BankStore(tmp_path))
    assert at10.n_loaded_points == 0
    counts10 = at10.stats(POINTS)
    assert at10.n_simulated_runs == 6
    # the same runs, the same crashes, the changes counted anew at 10 ms
    np.testing.assert_array_equal(counts10[..., 0], counts50[..., 0])
    manifests = [json.loads(p.read_text()) for p in tmp_path.glob("*.json")]
    assert [m["measure"]["step_s"] for m in manifests] == [0.05]


def test_the_model_key_covers_the_model_source(monkeypatch, tmp_path):
    model_key.cache_clear()
    base = model_key()
    assert model_key() == base  # deterministic
    files = bank_store._source_files()
    names = {p.name for p in files}
    assert {"agent.py", "scl.py", "ccl.py", "engine.py", "measures.py"} <= names
    assert "strategy_steps.py" in names  # the measure's steps and held runs
    edited = tmp_path / "scl.py"
    edited.write_text(next(p for p in files if p.name == "scl.py").read_text() + "\n# edit\n")
    monkeypatch.setattr(
        bank_store,
        "_source_files",
        lambda: [edited if p.name == "scl.py" else p for p in files],
    )
    model_key.cache_clear()
    try:
        assert model_key() != base  # one changed model file: another model version
    finally:
        monkeypatch.undo()
        model_key.cache_clear()
    assert model_key() == base


def test_bank_dir_is_beside_the_sqlite_file_unless_given(tmp_path, monkeypatch):
    monkeypatch.delenv(bank_store.ENV_VAR, raising=False)
    db = tmp_path / "sub" / "study.sqlite"
    assert default_dir(f"sqlite:///{db}") == db.parent.resolve() / "fit-bank"
    monkeypatch.setenv(bank_store.ENV_VAR, str(tmp_path / "elsewhere"))
    assert default_dir(f"sqlite:///{db}") == tmp_path / "elsewhere"


def test_an_unreadable_entry_is_rebuilt_not_trusted(tmp_path):
    b = _bank(BankStore(tmp_path))
    b.stats(POINTS)
    b.save()
    for p in tmp_path.glob("*.npz"):
        p.write_bytes(b"not an npz file")
    again = _bank(BankStore(tmp_path))
    assert again.n_loaded_points == 0
    again.stats(POINTS)
    assert again.n_simulated_runs == 6


def test_in_memory_store_shares_a_bank_within_one_command():
    store = BankStore(None)
    a = _bank(store)
    a.stats(POINTS)
    a.save()
    b = _bank(store)
    b.stats(POINTS)
    assert b.n_simulated_runs == 0 and b.n_loaded_points == 3
