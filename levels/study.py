"""Study files: blocks of trials, level x condition, expanded per participant.

A study file is TOML, like PsychoPy's conditions files (schema and bundled
examples: :mod:`levels.study_schema`, ``levels/studies/``)::

    [study]
    id = "factorial"
    [[blocks]]
    name = "main"
    levels = ["a", "b", "c", "d", "e", "f"]
    factors = { drift = ["on", "off"], input_noise = ["none", "weak", "strong"] }
    order = "random"                       # fixed | random | counterbalanced
    probes = { level = false, after_trial = true }

A block's *cells* are its levels crossed with every combination of its factors'
values; each cell is played ``repetitions`` times. :func:`expand` turns a study into
the list of trials one participant plays, deterministically: each trial holds the
concrete :class:`~levels.format.Level` (overrides and probes applied, so its content
hash says exactly what was played), the condition labels and its run seed.

Seeds follow experiment/plan.py (docs/design.md §3): the run seed of the trial at
position ``i`` is ``SeedSequence([master, participant, session, i])``; a random order
draws from ``SeedSequence([master, participant, session, ORDER_STREAM, block, rep])``.
No global RNG is touched, so the model (``soclab simulate --study``) meets exactly the
disturbances and noise a participant with that code meets.
"""

from __future__ import annotations

import copy
import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w
from pydantic import ValidationError
from soclab.common.errors import BadInput
from soclab.common.safeload import bounded, exists, load_toml
from soclab.common.seeding import (
    CODE_PATTERN,
    balanced_latin_square,
    participant_number,
    run_seed,
)
from soclab.levels.format import parse_level
from soclab.levels.level import NOISE_PRESETS, Level
from soclab.levels.registry import BUNDLED_DIR, resolve_id
from soclab.levels.study_overrides import apply, check_paths
from soclab.levels.study_schema import (
    BUILTIN_FACTORS,
    MAX_PROBES,
    MAX_PROBES_PER_TRIAL,
    MAX_TRIALS,
    Block,
    StudyFile,
    one_line,
    suggest,
)

STUDIES_DIR = Path(__file__).resolve().parent / "studies"
#: Extra SeedSequence word of the order streams, so they never equal a run seed.
ORDER_STREAM = 0x0DE5
#: Name of the probe that ``after_trial`` places at the level end.
END_OF_TRIAL = "end_of_trial"


@dataclass(frozen=True)
class Study:
    """A validated study file and where its level paths are resolved from."""

    spec: StudyFile
    source: str
    base_dir: Path

    @property
    def id(self) -> str:
        return self.spec.study.id


@dataclass(frozen=True)
class Trial:
    """One trial of one participant: what is played, under which condition, with which seed."""

    index: int  # position in the participant's sequence: the run seed's ``order``
    block: str
    block_index: int
    cell: int  # (level, condition) cell within the block, in file order
    repetition: int
    base_level: str  # id of the level file the trial was built from
    conditions: Mapping[str, str]  # factor -> value
    level: Level
    seed: int
    after_trial: bool  # ask about the whole trial at its end (also when truncated)
    table: Mapping[str, Any]  # the level as a TOML table, to store with the run

    @property
    def level_hash(self) -> str:
        return self.level.content_hash

    def level_toml(self) -> str:
        """The trial's level as TOML text; parsing it gives the same content hash."""
        return tomli_w.dumps(copy.deepcopy(dict(self.table)))

    def label(self) -> str:
        cond = ", ".join(f"{k}={v}" for k, v in self.conditions.items())
        return f"{self.base_level} ({cond})" if cond else self.base_level


# ----------------------------------------------------------------- seeds & order
def cell_order(
    block: Block, n_cells: int, block_index: int, rep: int, pnum: int, session: int, master: int
) -> list[int]:
    """The order of a block's cells in one repetition, for one participant."""
    if block.order == "fixed":
        return list(range(n_cells))
    if block.order == "counterbalanced":
        rows = balanced_latin_square(n_cells)
        return rows[(pnum + rep) % len(rows)]
    ss = np.random.SeedSequence([master, pnum, session, ORDER_STREAM, block_index, rep])
    return [int(i) for i in np.random.Generator(np.random.PCG64(ss)).permutation(n_cells)]


# ----------------------------------------------------------------------- loading
def load_study(path: str | Path) -> Study:
    """Read and validate a study file by path or bundled name ('paper', 'factorial')."""
    p = Path(path)
    if not exists(p) and exists(STUDIES_DIR / f"{p.name}.toml"):
        p = STUDIES_DIR / f"{p.name}.toml"
    try:
        data = load_toml(p, "study file")
    except BadInput as exc:
        if not str(exc).endswith("study file not found"):
            raise
        known = ", ".join(s.stem for s in sorted(STUDIES_DIR.glob("*.toml")))
        raise BadInput(f"{exc} (bundled studies: {known})") from None
    return bounded(str(p), lambda: parse_study(data, str(p), p.parent))


def parse_study(data: Mapping[str, Any], source: str, base_dir: Path | None = None) -> Study:
    """Validate a parsed study table; BadInput names file, field and value."""
    try:
        spec = StudyFile.model_validate(data)
    except ValidationError as exc:
        raise BadInput(one_line(source, exc)) from None
    study = Study(spec, source, base_dir or Path.cwd())
    for name in spec.factors:
        if name in BUILTIN_FACTORS:
            raise BadInput(f"{source}: field 'factors.{name}': '{name}' is a built-in factor")
        for value, sets in spec.factors[name].items():
            check_paths(source, f"factors.{name}.{value}", sets)
    _check_size(spec, source)
    names = [b.name for b in spec.blocks]
    for bi, block in enumerate(spec.blocks):
        where = f"blocks[{bi}]"
        if names.count(block.name) > 1:
            raise BadInput(f"{source}: field '{where}.name': block {block.name!r} appears twice")
        check_paths(source, f"{where}.set", block.overrides)
        for factor, values in block.factors.items():
            known = BUILTIN_FACTORS.get(factor) or tuple(spec.factors.get(factor, {}))
            if not known:
                allowed = [*BUILTIN_FACTORS, *spec.factors]
                raise BadInput(
                    f"{source}: field '{where}.factors.{factor}': unknown factor"
                    f"{suggest(factor, allowed)} (built-in: drift, input_noise; "
                    "define others under [factors])"
                )
            for v in values:
                if v not in known:
                    raise BadInput(
                        f"{source}: field '{where}.factors.{factor}': unknown value {v!r}"
                        f"{suggest(v, known)} (values: {', '.join(known)})"
                    )
        for li, name in enumerate(block.levels):
            _base_table(study, name, f"{where}.levels[{li}]")  # fails early on a bad level
    return study


@dataclass(frozen=True)
class _Base:
    id: str
    table: dict[str, Any]


def _base_table(study: Study, name: str, where: str) -> _Base:
    """The raw TOML table of a level named by bundled id, alias or path."""
    level_id = resolve_id(name)
    path = BUNDLED_DIR / f"{level_id}.toml" if level_id else study.base_dir / name
    if level_id is None and not exists(path):
        raise BadInput(
            f"{study.source}: field '{where}': level {name!r} is neither a bundled level "
            f"nor a file (looked for {path})"
        )
    try:
        table = load_toml(path, "level file")
    except BadInput as exc:
        raise BadInput(f"{study.source}: field '{where}': {exc}") from None
    level = parse_level(table, str(path))
    return _Base(level.id, table)


# ----------------------------------------------------------------------- trials
def _check_size(spec: StudyFile, source: str) -> None:
    """A participant's plan may hold at most MAX_TRIALS trials (counted, not built)."""
    total = 0
    for bi, block in enumerate(spec.blocks):
        n_cells = len(block.levels) * math.prod(len(v) for v in block.factors.values())
        total += n_cells * block.repetitions
        if total > MAX_TRIALS:
            raise BadInput(
                f"{source}: field 'blocks[{bi}].repetitions': the study would have more than "
                f"{MAX_TRIALS} trials per participant ({n_cells} cells x {block.repetitions} "
                "repetitions in this block)"
            )


def _condition_sets(study: Study, factor: str, value: str) -> dict[str, Any]:
    """The level-field overrides of one factor value."""
    if factor == "drift":
        return {"drift": []} if value == "off" else {}
    if factor == "input_noise":
        return {"input_noise": {} if value == "none" else {"level": value}}
    return dict(study.spec.factors[factor][value])


def _probes(level: Level, block: Block, source: str, where: str) -> list[dict[str, Any]]:
    """The trial's probes: the level's own (if kept), at positions, periodic, at the end."""
    spec = block.probes
    out = [{"y": p.y, "name": p.name} for p in level.probes] if spec.level else []
    out += [{"y": float(y), "name": f"at_{y:g}"} for y in spec.at_y]
    if spec.every_s is not None:
        step = spec.every_s * level.descent_speed
        ys = level.start_y + step * np.arange(1, int((level.length - level.start_y) / step) + 1)
        out += [
            {"y": float(y), "name": f"every_{spec.every_s:g}s_{k + 1}"}
            for k, y in enumerate(ys)
            if y < level.length
        ]
    if spec.after_trial:
        out.append({"y": level.length, "name": END_OF_TRIAL})
    for p in out:
        if p["y"] > level.length:
            raise BadInput(
                f"{source}: field '{where}.probes.at_y': probe at y={p['y']:g} lies past "
                f"the end of level {level.id} ({level.length:g})"
            )
        if p["y"] < level.start_y:
            raise BadInput(
                f"{source}: field '{where}.probes.at_y': probe at y={p['y']:g} lies before "
                f"the start of level {level.id} (start_y {level.start_y:g}): never asked"
            )
    if len(out) > MAX_PROBES_PER_TRIAL:
        raise BadInput(
            f"{source}: field '{where}.probes': {len(out)} probes in one trial of level "
            f"{level.id}, more than {MAX_PROBES_PER_TRIAL}"
        )
    return sorted(out, key=lambda p: p["y"])


def build_level(
    study: Study, block_index: int, base: _Base, conditions: Mapping[str, str]
) -> tuple[Level, dict[str, Any]]:
    """The concrete level of one cell: block overrides, then conditions, then probes."""
    block = study.spec.blocks[block_index]
    where = f"blocks[{block_index}]"
    table = copy.deepcopy(base.table)
    for path, value in block.overrides.items():
        apply(table, study.source, f'{where}.set."{path}"', path, value)
    for factor, value in conditions.items():
        for path, v in _condition_sets(study, factor, value).items():
            apply(table, study.source, f"{where}.factors.{factor}", path, v)
    label = ", ".join(f"{k}={v}" for k, v in conditions.items())
    source = f"{study.source} (block {block.name}, level {base.id}{', ' + label if label else ''})"
    level = parse_level(table, source)
    table["probes"] = _probes(level, block, study.source, where)
    level = parse_level(table, source)
    base_hash = parse_level(base.table, source).content_hash
    if level.content_hash != base_hash:
        # A changed level gets its own id, so a session can store each one's text by id.
        table["level"] = {**table["level"], "id": f"{base.id[:55]}-{level.content_hash[:8]}"}
        if label:
            table["level"]["title"] = f"{level.title} ({label})"
        table["level"].pop("aliases", None)
        level = parse_level(table, source)
    return level, table


def cells(study: Study, block_index: int) -> list[tuple[_Base, dict[str, str]]]:
    """A block's (level, condition) cells in file order: levels outer, factors inner."""
    block = study.spec.blocks[block_index]
    bases = [
        _base_table(study, n, f"blocks[{block_index}].levels[{i}]")
        for i, n in enumerate(block.levels)
    ]
    names = list(block.factors)
    combos = list(itertools.product(*(block.factors[n] for n in names)))
    return [(b, dict(zip(names, c, strict=True))) for b in bases for c in combos]


def expand(
    study: Study, participant: str, session: int = 0, master: int | None = None
) -> list[Trial]:
    """The trials participant ``participant`` plays in session ``session``, in order.

    ``master`` defaults to the study's ``master_seed``; ``session`` counts from 0
    as experiment/session.py does. Deterministic: same arguments, same trials.
    """
    master = study.spec.study.master_seed if master is None else master
    if not isinstance(participant, str) or not CODE_PATTERN.fullmatch(participant):
        raise BadInput(
            f"--participant {participant!r}: a participant code is 2-32 letters, digits, "
            "'_' or '-' (pseudonymous; never a name)"
        )
    pnum = participant_number(participant)
    trials: list[Trial] = []
    n_probes = 0
    for bi, block in enumerate(study.spec.blocks):
        block_cells = cells(study, bi)
        built = [build_level(study, bi, base, cond) for base, cond in block_cells]
        n_probes += block.repetitions * sum(len(level.probes) for level, _ in built)
        if n_probes > MAX_PROBES:
            raise BadInput(
                f"{study.source}: field 'blocks[{bi}].probes': the study would ask more than "
                f"{MAX_PROBES} probes per participant"
            )
        for rep in range(block.repetitions):
            for ci in cell_order(block, len(block_cells), bi, rep, pnum, session, master):
                base, cond = block_cells[ci]
                level, table = built[ci]
                index = len(trials)
                trials.append(
                    Trial(
                        index=index,
                        block=block.name,
                        block_index=bi,
                        cell=ci,
                        repetition=rep,
                        base_level=base.id,
                        conditions=dict(cond),
                        level=level,
                        seed=run_seed(master, participant, session, index),
                        after_trial=block.probes.after_trial,
                        table=table,
                    )
                )
    return trials


__all__ = ["NOISE_PRESETS", "Study", "Trial", "expand", "load_study", "parse_study"]
