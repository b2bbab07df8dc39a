"""The retrospective judgement (model/judgement.py): forms, periods, events, batching."""

from __future__ import annotations

import numpy as np
import pytest
from soclab.model import judgement as J

T = 600  # 10 s at 60 Hz


def flat(n: int, value: float = 0.8, t: int = T) -> np.ndarray:
    return np.full((n, t), value)


def whole(n: int, t: int = T) -> tuple[np.ndarray, np.ndarray]:
    return np.zeros(n, dtype=np.int64), np.full(n, t)


def test_a_crash_long_before_the_probe_lowers_the_judgement_but_not_the_snapshot():
    ll, hl = flat(2), flat(2)
    crash = np.zeros((2, T), dtype=bool)
    crash[0, 100] = True
    ll[0, 100:160] = 0.2  # the model's own LL SoC dips after the crash and recovers
    start, end = whole(2)
    out = {f: J.judge(ll, hl, crash, None, start, end, form=f) for f in J.FORMS}
    assert out["snapshot"][0] == out["snapshot"][1]
    for form in ("peak_end", "trough", "recency"):
        assert out[form][0] < out[form][1], form
    # peak-end: the worst moment (no control) and the good end, averaged
    assert out["peak_end"][0] == pytest.approx(0.5 * 0.0 + 0.5 * 0.8)
    assert out["peak_end"][1] == pytest.approx(0.8)


def test_recency_weights_a_late_dip_more_than_an_early_one_and_peak_end_does_not_care():
    m = flat(2)
    m[0, 50:80] = 0.1  # early
    m[1, 500:530] = 0.1  # late, but over before the period ends
    start, end = whole(2)
    rec = J.recency_weighted(m, start, end)
    assert rec[1] < rec[0] < 0.8
    pe = J.peak_end(m, start, end)
    assert pe[0] == pytest.approx(pe[1])


def test_peak_end_neglects_duration_and_a_better_end_improves_the_memory():
    # Kahneman et al. (1993): the same bad episode with a milder tail added is
    # remembered as better, though it contains strictly more low control.
    bad = np.concatenate([np.full(300, 0.8), np.full(120, 0.2)])
    longer = np.concatenate([bad, np.full(120, 0.5)])
    m = np.stack([np.pad(bad, (0, 120), constant_values=np.nan), longer])
    start = np.zeros(2, dtype=np.int64)
    end = np.array([420, 540])
    pe = J.peak_end(np.nan_to_num(m), start, end)
    assert pe[1] > pe[0]
    # duration neglect: a longer stretch of the same low control changes nothing
    m2 = np.stack(
        [
            np.r_[np.full(300, 0.8), np.full(60, 0.2), np.full(240, 0.8)],
            np.r_[np.full(300, 0.8), np.full(240, 0.2), np.full(60, 0.8)],
        ]
    )
    pe2 = J.peak_end(m2, *whole(2))
    assert pe2[0] == pytest.approx(pe2[1])
    assert J.recency_weighted(m2, *whole(2))[1] < J.recency_weighted(m2, *whole(2))[0]


def test_recency_closed_form_equals_the_belief_adjustment_recursion():
    rng = np.random.default_rng(3)
    m = rng.uniform(0, 1, size=(3, 200))
    start, end = np.array([0, 20, 150]), np.array([200, 120, 151])
    got = J.recency_weighted(m, start, end, half_life_s=0.5)
    w = 1 - 2 ** (-(1 / 60) / 0.5)
    for i in range(3):
        s = m[i, start[i]]
        for x in m[i, start[i] + 1 : end[i]]:
            s = s + w * (x - s)  # Hogarth & Einhorn: S_k = S_{k-1} + w (x_k - S_{k-1})
        assert got[i] == pytest.approx(s, rel=1e-12)


def test_periods_since_the_last_probe_forget_what_the_previous_probe_covered():
    ll, hl = flat(1), flat(1)
    crash = np.zeros((1, T), dtype=bool)
    crash[0, 50] = True
    start, end = J.probe_periods(np.array([299, 599]))
    assert start.tolist() == [0, 300] and end.tolist() == [300, 600]
    since = J.judge(
        np.repeat(ll, 2, 0), np.repeat(hl, 2, 0), np.repeat(crash, 2, 0), None, start, end
    )
    assert since[0] < 0.8 and since[1] == pytest.approx(0.8)
    ts, te = J.probe_periods(np.array([299, 599]), scope="trial")
    assert ts.tolist() == [0, 0] and te.tolist() == [300, 600]
    trial = J.judge(
        np.repeat(ll, 2, 0),
        np.repeat(hl, 2, 0),
        np.repeat(crash, 2, 0),
        None,
        ts,
        te,
        form="trough",
    )
    assert trial[1] == pytest.approx(0.0)
    with pytest.raises(ValueError, match="scope"):
        J.probe_periods(np.array([1]), scope="block")


def test_momentary_blends_ll_and_hl_and_marks_events_for_one_moment():
    ll, hl = flat(3, 0.6), flat(3, 1.0)
    hl[2] = np.nan  # the baseline has no HL SoC: it judges from LL
    crash = np.zeros((3, T), dtype=bool)
    switch = np.zeros((3, T), dtype=bool)
    crash[0, 10] = True
    switch[1, 10] = True
    m = J.momentary(ll, hl, crash, switch, w_hl=0.5, switch_drop=0.1)
    moment = round(J.MOMENT_S * 60)
    assert m[0, 9] == pytest.approx(0.8) and m[0, 10] == 0 and m[0, 10 + moment - 1] == 0
    assert m[0, 10 + moment] == pytest.approx(0.8)
    assert m[1, 10] == pytest.approx(0.7) and m[1, 10 + moment] == pytest.approx(0.8)
    assert np.allclose(m[2], 0.6)


def test_forms_judge_each_agent_alone_whatever_the_batch():
    rng = np.random.default_rng(0)
    ll, hl = rng.uniform(0.3, 1, (50, T)), rng.uniform(0.3, 1, (50, T))
    crash = rng.random((50, T)) < 0.002
    switch = rng.random((50, T)) < 0.002
    start = rng.integers(0, 200, 50)
    end = rng.integers(300, T + 1, 50)
    for form in J.FORMS:
        batch = J.judge(ll, hl, crash, switch, start, end, form=form)
        for i in (0, 17, 49):
            one = J.judge(
                ll[i : i + 1],
                hl[i : i + 1],
                crash[i : i + 1],
                switch[i : i + 1],
                start[i : i + 1],
                end[i : i + 1],
                form=form,
            )
            assert one[0] == batch[i], form
        assert np.all((batch >= 0) & (batch <= 1))


def test_bad_periods_and_forms_are_refused():
    m = flat(1)
    with pytest.raises(ValueError, match="empty period"):
        J.peak_end(m, np.array([10]), np.array([10]))
    with pytest.raises(ValueError, match="judgement form"):
        J.judge(m, m, None, None, *whole(1), form="mean")


@pytest.mark.slow
def test_on_the_model_the_chosen_form_separates_crash_trials_more_than_the_snapshot():
    """On 72 trials of the factorial study the peak-end judgement rates crash trials
    far lower than the others (measured d = -2.71) and separates them more than the
    snapshot of HL SoC at the probe (d = 0.15), which forgets a crash the ship has
    recovered from by the end of the trial. K = 0.3 crashes in 4 of the 72 trials
    (K = 0.5 in 2, too few to compare)."""
    from soclab.model.judgement_compare import compare

    doc = compare(participants=2, k=0.3)  # 72 trials of the factorial study
    assert doc["crash_trials"] >= 3
    table = doc["table"]
    d_chosen = table[J.DEFAULT_FORM]["crash"]["d"]
    assert d_chosen < -1.0
    assert d_chosen < table["snapshot"]["crash"]["d"] - 0.5
