"""``soclab simulate``: output, bad input (exit 2) and recording to the database."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import numpy as np
import pytest
from soclab.cli.main import main


def test_simulate_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert (
        main(
            [
                "simulate",
                "--level",
                "d",
                "--k",
                "0.3",
                "--threshold",
                "0.7",
                "--seeds",
                "2",
                "--json",
            ]
        )
        == 0
    )
    doc = json.loads(capsys.readouterr().out)
    assert doc["level"] == "d_unmarked_medium_long"
    assert doc["params"]["k"] == 0.3 and doc["params"]["threshold"] == 0.7
    assert len(doc["runs"]) == 2
    for r in doc["runs"]:
        assert {"crashes", "strategy_selections", "mean_ll_soc", "mean_hl_soc"} <= set(r)
        assert r["strategy_selections"] == len(r["strategies"]) >= 1


def test_simulate_text_baseline(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "--level", "b", "--baseline", "--seeds", "1"]) == 0
    out = capsys.readouterr().out
    assert "baseline" in out and "crashes" in out and "mean:" in out


@pytest.mark.parametrize(
    "argv",
    [
        ["simulate", "--level", "a", "--k", "1.5"],
        ["simulate", "--level", "a", "--threshold", "-1"],
        ["simulate", "--level", "a", "--baseline", "--k", "0.5"],
        ["simulate", "--level", "no_such_level"],
        ["simulate", "--level", "a", "--seeds", "0"],
    ],
)
def test_bad_input_exits_2_with_one_line(
    argv: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exc:
        code = main(argv)
        raise SystemExit(code)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err and "\n" not in err


def test_simulate_records_runs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    db = tmp_path / "m.sqlite"
    argv = ["simulate", "--level", "a", "--seeds", "2", "--json", "--db", f"sqlite:///{db}"]
    assert main(argv) == 0
    doc = json.loads(capsys.readouterr().out)
    assert len(doc["recorded_run_ids"]) == 2
    con = sqlite3.connect(db)
    kinds = {k for (k,) in con.execute("select kind from participant")}
    assert kinds == {"model"}
    (params,) = con.execute("select model_params from session").fetchone()
    assert json.loads(params)["threshold"] == 0.5
    n_frames = con.execute("select count(*) from frame").fetchone()[0]
    n_model = con.execute("select count(*) from model_frame").fetchone()[0]
    assert n_frames == n_model > 2000
    events = {k for (k,) in con.execute("select kind from event")}
    assert {"strategy_selected", "action_field_rebuilt"} <= events
    probes = con.execute("select respondent, scale, rating, hl_soc from probe_response").fetchall()
    assert len(probes) == 2 and all(p[0] == "model" and p[1] == "1-7" for p in probes)
    # the rating is the retrospective judgement, stored beside it as a probe_judgement
    # event of the same run and tick (design §4.6), mapped by round(1 + 6 j)
    judged = con.execute(
        "select p.rating, e.payload from probe_response p join event e "
        "on e.run_id = p.run_id and e.tick = p.tick and e.kind = 'probe_judgement'"
    ).fetchall()
    assert len(judged) == 2
    for rating, payload in judged:
        j = json.loads(payload)
        assert j["form"] == "peak_end" and j["scope"] == "since_last"
        assert rating == np.floor(1 + 6 * j["judgement"] + 0.5)
