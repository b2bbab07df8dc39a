"""The per-person response mapping (analysis/ordinal.py) on synthetic raters."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from soclab.analysis.ordinal import fit_mapping, fit_participants, summary
from soclab.common.errors import BadInput

SLOPE = 8.0
WIDE = [2.5, 3.3, 4.1, 4.9, 5.7, 6.5]  # uses 1..7
NARROW = [-30, -20, -10, 4.0, 5.0, 6.2]  # never below 4: uses 4..7


def rater(cuts, n=80, seed=0, slope=SLOPE):
    """Judgements and the ratings a person with these cut points gives (logit link)."""
    rng = np.random.default_rng(seed)
    j = rng.uniform(0.3, 0.9, n)
    latent = slope * j + rng.logistic(size=n)
    return j, np.digitize(latent, cuts) + 1


def test_a_narrow_scale_user_is_read_as_the_same_control_as_a_wide_one():
    j, wide = rater(WIDE, seed=1)
    _, narrow = rater(NARROW, seed=1)  # the same person, the same moments, other scale use
    assert set(wide) == set(range(1, 8)) and set(narrow) == {4, 5, 6, 7}
    fw, fn = fit_mapping(j, wide, participant="W"), fit_mapping(j, narrow, participant="N")
    assert fw.ok and fn.ok and len(fw.cuts) == 6 and len(fn.cuts) == 3
    # read as numbers, the narrow rater seems to feel much more control ...
    raw = ((narrow - 1) / 6).mean() - ((wide - 1) / 6).mean()
    assert raw > 0.1
    # ... read through their own mappings, both say the same about control
    iw, inn = fw.implied_judgement(wide), fn.implied_judgement(narrow)
    assert abs(iw.mean() - inn.mean()) < 0.02
    assert np.corrcoef(iw, inn)[0, 1] > 0.9
    # and both follow the judgement equally strongly, near the true slope
    for f in (fw, fn):
        assert abs(f.slope - SLOPE) < 2.5 * f.slope_se
    assert abs(fw.slope - fn.slope) < 2 * np.hypot(fw.slope_se, fn.slope_se)


def test_slope_and_cut_points_are_recovered_and_the_mapping_reproduces_ratings():
    j, r = rater(WIDE, n=2000, seed=2)
    f = fit_mapping(j, r)
    assert f.slope == pytest.approx(SLOPE, rel=0.1)
    assert np.allclose(f.cuts, WIDE, atol=0.4)
    assert f.aic == pytest.approx(2 * 7 - 2 * f.llf) and f.bic > f.aic
    p = f.proba(np.array([0.2, 0.6, 1.0]))
    assert np.allclose(p.sum(axis=1), 1) and np.all(np.diff(f.expected_rating([0.2, 0.6, 1.0])) > 0)
    sim = f.sample(j, np.random.default_rng(3))
    freq = lambda x: np.bincount(x, minlength=8)[1:] / len(x)  # noqa: E731
    assert np.abs(freq(sim) - freq(r)).max() < 0.04


def test_a_gap_in_the_used_categories_is_fine():
    j, r = rater(WIDE, n=300, seed=4)
    r = np.where((r == 3) | (r == 4), 5, r)  # never uses 3 or 4
    f = fit_mapping(j, r)
    assert f.ok and list(f.categories) == [1, 2, 5, 6, 7] and len(f.cuts) == 4
    with pytest.raises(BadInput, match="not one they used"):
        f.implied_judgement([3])


@pytest.mark.parametrize(
    "make, reason",
    [
        (lambda j, r: (j[:5], r[:5]), "too few ratings (5"),
        (lambda j, r: (j, np.full_like(r, 6)), "constant ratings (all 6)"),
        (lambda j, r: (np.full_like(j, 0.5), r), "does not vary"),
        (lambda j, r: (j, np.where(j > 0.6, 6, 3)), "perfectly ordered"),
    ],
)
def test_what_cannot_be_estimated_is_flagged_not_crashed(make, reason):
    j, r = make(*rater(WIDE, seed=5))
    f = fit_mapping(j, r, participant="P9")
    assert not f.ok and reason in f.reason
    with pytest.raises(ValueError, match="P9: no mapping"):
        f.expected_rating(0.5)


@pytest.mark.parametrize(
    "j, r, message",
    [
        ([0.5] * 9, [1, 2, 3, 4, 5, 6, 7, 8, 1], "rating 8 is not a whole number on the 1-7 scale"),
        ([0.5] * 9, [1, 2, 3, 4, 5, 6, 7, 2.5, 1], "rating 2.5"),
        ([0.5] * 8 + [np.nan], [1] * 9, "missing"),
        ([0.5] * 8, [1] * 9, "one length"),
    ],
)
def test_bad_ratings_raise_bad_input(j, r, message):
    with pytest.raises(BadInput, match=message):
        fit_mapping(np.array(j), np.array(r, dtype=float), participant="P1")


def test_fit_per_participant_from_a_long_table_says_who_could_not_be_fitted():
    j1, r1 = rater(WIDE, seed=6)
    j2, r2 = rater(NARROW, seed=7)
    df = pd.concat(
        [
            pd.DataFrame({"participant": "P01", "judgement": j1, "rating": r1}),
            pd.DataFrame({"participant": "P02", "judgement": j2, "rating": r2}),
            pd.DataFrame({"participant": "P03", "judgement": j2[:4], "rating": r2[:4]}),
        ]
    )
    fits = fit_participants(df)
    assert [fits[c].ok for c in ("P01", "P02", "P03")] == [True, True, False]
    table = summary(fits)
    assert table.loc[table.participant == "P02", "categories"].item() == "4-7"
    assert "too few" in table.loc[table.participant == "P03", "reason"].item()
    with pytest.raises(BadInput, match="missing column"):
        fit_participants(df.rename(columns={"rating": "score"}))
