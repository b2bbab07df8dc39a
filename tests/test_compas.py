"""The COMPAS importer: all four original files import, validate and play to the end."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from soclab.common.errors import BadInput
from soclab.levels.compas import import_compas
from soclab.levels.engine import Engine
from soclab.levels.format import load_level_file

REPO = Path(__file__).resolve().parents[1]
FILES = [
    ("level_1", "per-second"),
    ("level_2", "per-frame"),
    ("level_3", "per-frame"),
    ("level_training", "per-frame"),
]


@pytest.mark.parametrize(("name", "units"), FILES)
def test_compas_file_imports_validates_and_plays_to_the_end(compas_dir, tmp_path, name, units):
    src = compas_dir / f"{name}.json"
    level = import_compas(src, tmp_path, units=units)
    reread = load_level_file(tmp_path / f"{level.id}.toml")
    assert reread.content_hash == level.content_hash
    raw = json.loads(src.read_text())
    scale = 60 if units == "per-frame" else 1
    assert level.descent_speed == raw["speed"] * scale
    assert len(level.drift) == len(raw["distortion"]) and len(level.obstacles) == len(
        raw["obstacles"]
    )
    assert len(level.probes) == len(raw["questionnaires"])
    assert not level.input_noise_enabled and len(level.input_noise) == len(raw["input_noise"])
    engine = Engine(reread, 1)
    engine.reset([0])
    while not engine.done[0]:
        res = engine.step(np.zeros(1, dtype=int))
    assert res.terminated[0], "the level must end by reaching its end, not by the time limit"


def test_units_per_frame_vs_per_second(compas_dir, tmp_path):
    a = import_compas(compas_dir / "level_2.json", tmp_path / "a.toml", units="per-frame")
    b = import_compas(compas_dir / "level_1.json", tmp_path / "b.toml", units="per-second")
    assert a.descent_speed == 360 and b.descent_speed == 50
    assert a.steer_speed == 120
    # level_2 read per second would take an hour: a unit mistake, rejected as such
    with pytest.raises(BadInput, match=r"descent_speed.*3732 s.*wrong units"):
        import_compas(compas_dir / "level_2.json", tmp_path / "c.toml", units="per-second")
    assert {z.marker for z in a.drift} >= {None, "yellow", "orange", "red", "purple"}


def test_bad_compas_colour_is_named_and_nothing_is_written(tmp_path):
    data = {
        "segments": {
            "0": [{"x": 250, "y": 0}, {"x": 250, "y": 500}],
            "1": [{"x": 550, "y": 0}, {"x": 550, "y": 500}],
        },
        "distortion": [
            {
                "start_y": 10,
                "height": 50,
                "type": "uniform",
                "dir": "toLeft",
                "strength": 1,
                "color": "rgb(1,2,3)",
            }
        ],
        "speed": 6,
        "input_strength": 2,
    }
    src = tmp_path / "odd.json"
    src.write_text(json.dumps(data))
    with pytest.raises(
        BadInput,
        match=r"odd.json: field 'distortion\[0\].color': unknown marker colour 'rgb\(1,2,3\)'",
    ):
        import_compas(src, tmp_path)
    assert not list(tmp_path.glob("*.toml"))


def test_import_compas_cli(compas_dir, tmp_path):
    out = tmp_path / "t.toml"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "soclab.cli.main",
            "levels",
            "import-compas",
            str(compas_dir / "level_training.json"),
            "-o",
            str(out),
        ],
        capture_output=True,
        text=True,
        cwd=REPO,
    )
    assert proc.returncode == 0, proc.stderr
    assert load_level_file(out).id == "compas_level_training"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "soclab.cli.main",
            "levels",
            "import-compas",
            str(tmp_path / "missing.json"),
            "-o",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        cwd=REPO,
    )
    assert proc.returncode == 2 and "missing.json: file not found" in proc.stderr
