"""Fingerprint the model's output, to check that a speed change changes no result.

A developer tool, not a test: its reference is this machine's floating point, so it is
kept out of the test suite (pytest collects ``tests/`` only). Run it before a change
with ``--write FILE`` and after it with ``--check FILE``::

    .venv/bin/python tools/trace_hashes.py --write /tmp/ref.json
    ... change the code ...
    .venv/bin/python tools/trace_hashes.py --check /tmp/ref.json

``--check`` prints each differing fingerprint (at most 40) and exits 1 if any differs,
0 if all agree.

Per paper level and parameter set it runs :func:`model.simulation.simulate` with internals
and frames on a batch of three and of one, and hashes every frame column, every internal trace, the
events, the probe answers and the run summary; a shadow replay (imposed keys) and a
mixed batch (full with fixed and dynamic K, and the baseline) are hashed too. Any bit
that moves shows as a differing hash, named by level, parameter set and field.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

import numpy as np
from soclab.analysis.replay.shadow import shadow_run
from soclab.levels.registry import paper_levels
from soclab.model.params import ModelParams
from soclab.model.simulation import simulate

SEEDS = [0, 7, 123]


def param_sets() -> dict[str, list[ModelParams] | ModelParams]:
    base = {
        "k0.1": ModelParams.full(k=0.1, threshold=0.5),
        "k0.5": ModelParams.full(k=0.5, threshold=0.5),
        "k0.9": ModelParams.full(k=0.9, threshold=0.5),
        "t0.3": ModelParams.full(k=0.5, threshold=0.3),
        "t0.7": ModelParams.full(k=0.5, threshold=0.7),
        "kdyn": ModelParams.full(k=None, threshold=0.5),
        "baseline": ModelParams.baseline(),
    }
    out: dict[str, list[ModelParams] | ModelParams] = {}
    for name, p in base.items():
        out[name] = p
        out[name + "-quiet"] = p.without_noise()
    mixed = [base["k0.5"], base["baseline"], base["kdyn"]]
    out["mixed"] = mixed
    out["mixed-quiet"] = [p.without_noise() for p in mixed]
    return out


def _h(obj) -> str:
    if isinstance(obj, np.ndarray):
        data = f"{obj.dtype}{obj.shape}".encode() + np.ascontiguousarray(obj).tobytes()
    else:
        data = json.dumps(obj, sort_keys=True, default=repr).encode()
    return hashlib.sha256(data).hexdigest()[:16]


def _add_run(out: dict[str, str], key: str, r) -> None:
    """The fingerprints of one simulation's frames, traces, events and probes under ``key``."""
    for k, v in sorted(r.frames.items()):
        out[f"{key}/frame.{k}"] = _h(v)
    for k, v in sorted(r.traces.items()):
        out[f"{key}/trace.{k}"] = _h(v)
    out[f"{key}/events"] = _h(r.events)
    out[f"{key}/probes"] = _h(r.probes)


def fingerprints() -> dict[str, str]:
    out: dict[str, str] = {}
    for lv in paper_levels():
        for name, params in param_sets().items():
            r = simulate(lv, params, SEEDS, record_internals=True, record_frames=True)
            key = f"{lv.id}/{name}"
            _add_run(out, key, r)
            out[f"{key}/summary"] = _h(r.summary())
            if not isinstance(params, list):  # a batch of one (the speed benchmark's case)
                r1 = simulate(lv, params, SEEDS[1:2], record_internals=True, record_frames=True)
                _add_run(out, f"{key}/single", r1)
        # shadow replay: the K = 0.1 run's keys imposed on a K = 0.9 agent
        src = simulate(lv, ModelParams.full(k=0.1, threshold=0.5), [3], record_frames=True)
        keys = src.frames["input"][:, 0]
        probes = [(p["tick"], p["name"]) for p in src.probes[0]]
        for name in ("k0.9", "baseline"):
            params = param_sets()[name]
            sh = shadow_run(lv, 3, keys, params, probes=probes)
            key = f"{lv.id}/shadow-{name}"
            for k, v in sorted(sh.traces.items()):
                out[f"{key}/trace.{k}"] = _h(v)
            out[f"{key}/model_input"] = _h(sh.model_input)
            out[f"{key}/events"] = _h(sh.events)
            out[f"{key}/probes"] = _h(sh.probe_answers)
        print(f"{lv.id}: done", file=sys.stderr, flush=True)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--write", type=Path, help="store the fingerprints here")
    g.add_argument("--check", type=Path, help="compare with the fingerprints stored here")
    a = ap.parse_args()
    fp = fingerprints()
    if a.write:
        a.write.write_text(json.dumps(fp, indent=1, sort_keys=True))
        print(f"{len(fp)} fingerprints written to {a.write}")
        return 0
    ref = json.loads(a.check.read_text())
    bad = sorted(k for k in ref.keys() | fp.keys() if ref.get(k) != fp.get(k))
    for k in bad[:40]:
        print(f"DIFFERS {k}: {ref.get(k)} -> {fp.get(k)}")
    print(f"{len(fp)} fingerprints, {len(bad)} differ")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
