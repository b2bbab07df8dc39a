"""The simulation bank of the per-participant fit: simulated statistics under common random numbers.

A fit compares a participant's per-level statistics (crash and strategy-change counts,
optionally the drift excursion; docs/design.md §5, §7) with the same statistics of
simulated runs at candidate parameters θ = (K, threshold). The R simulation seeds of a
level are fixed for a fit (``SeedSequence([seed, crc32(level id)])``), and every
candidate θ, and the baseline, is simulated with the same seeds (common random numbers):
the objective is a deterministic function of θ, differences between candidates are not
swamped by seed noise, and a simulated θ can be cached (:class:`SimBank`) and shared by
every participant fitted with the same seeds (recovery does). θ lives on a lattice of
step 1/40 in [0, 1]², which makes the cache exact (why 1/40: :mod:`analysis.fit.optimise`).
R is per base level: a study's trial levels share their base level's R in proportion
to the participant's runs (:func:`allocate_reps`), so a fit's cost follows its runs,
not its number of distinct trials.

Synthetic participants for recovery are simulated here too, with seeds that never meet
a fit's CRN seeds (:func:`analysis.fit.synthetic.participant_seeds`).
"""

from __future__ import annotations

import time
import zlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from soclab.analysis.fit.level_group import plan_tasks, simulate_group_task
from soclab.analysis.fit.run_stats import STATS, task_level
from soclab.common.errors import BadInput
from soclab.levels.variants import variant_key

#: The optional continuous statistic (``--stats counts+drift``).
DRIFT_STAT = "drift_excursion"
#: What ``--stats`` may name: the counts alone (default), the counts and the drift
#: response, or the counts and the probe ratings (analysis/fit/ratings.py).
STATS_CHOICES: tuple[str, ...] = ("counts", "counts+drift", "counts+ratings")
#: Floor of the SD of the drift excursion's Gaussian (px); see analysis.fit.likelihood.
DRIFT_SD_FLOOR = 1.0
#: Lattice: theta = index / LATTICE.
LATTICE = 40
#: Grid of cell midpoints (lattice indices 2, 6, …, 38 = 0.05, 0.15, …, 0.95).
GRID_INDEX = np.arange(2, LATTICE, 4)
METHOD = "synthetic-NB+DE(CRN)"
BASELINE = "baseline"


def allocate_reps(runs: dict[str, int], bases: dict[str, str], reps: int) -> dict[str, int]:
    """Simulated runs per candidate of each level: ``reps`` per base level, shared by its
    trial levels in proportion to the participant's runs of each.

    A base level played as itself (every paper level) keeps ``reps``. The trials of one
    base level (a study's level × conditions) share ``reps`` by the largest-remainder
    rule, each at least one run (so a base level with more trials than ``reps`` costs one
    run per trial); ties go to the smaller level id, so the allotment depends only on the
    levels and their runs. Why this budget:
    docs/design.md §7, "Simulation budget".
    """
    groups: dict[str, list[str]] = {}
    for lv in runs:
        groups.setdefault(bases.get(lv, lv), []).append(lv)
    out: dict[str, int] = {}
    for members in groups.values():
        if len(members) == 1:
            out[members[0]] = int(reps)
            continue
        total = sum(max(int(runs[lv]), 0) for lv in members) or len(members)
        quota = {lv: reps * max(int(runs[lv]), 0) / total for lv in members}
        share = {lv: max(1, int(np.floor(q))) for lv, q in quota.items()}
        left = reps - sum(share.values())
        order = sorted(members, key=lambda lv: (-(quota[lv] - np.floor(quota[lv])), lv))
        for lv in order[: max(left, 0)]:
            share[lv] += 1
        out |= share
    return {lv: out[lv] for lv in runs}


def crn_seeds(level_id: str, reps: int, seed: int) -> list[int]:
    """The R common-random-number seeds of a level for a fit with master ``seed``."""
    ss = np.random.SeedSequence([int(seed), zlib.crc32(level_id.encode())])
    return [int(s >> np.uint64(1)) for s in ss.generate_state(reps, np.uint64)]


def point_of(index: tuple[int, int] | None) -> tuple[float, float] | None:
    """Lattice index → (K, T); ``None`` (the baseline) stays ``None``."""
    return None if index is None else (index[0] / LATTICE, index[1] / LATTICE)


class SimBank:
    """Simulated statistics per lattice point under fixed CRN seeds, per level.

    ``stats(indices)`` returns (M, L, R, S) counts for lattice indices (or ``None`` for
    the baseline), ``drift(indices)`` the (M, L, R) drift excursions of the same runs,
    ``parts(indices)`` their probe-answer parts, simulating the points a level lacks on
    ``runner``: the levels of one base level that the model sees alike (a study's
    trials; :mod:`analysis.fit.level_group`) in one batch, split into tasks of at most
    ``chunk`` × ``reps`` runs. With a
    ``store`` (:class:`analysis.fit.bank_store.BankStore`) each level's points are read
    from disk first and :meth:`save` writes the new ones back, so a level is simulated
    once per model version, seeds and lattice, whichever participant needs it.

    ``level_reps`` gives a level fewer runs than ``reps`` (:func:`allocate_reps`: a
    study's trials share their base level's ``reps``); R is then the largest of them,
    and a level's runs past its own count are padding (counts 0, drift and parts NaN)
    that :attr:`rep_counts` tells apart. ``bases`` names each level's base level
    (:attr:`groups`), whose trials pool their dispersion in the likelihood.
    """

    def __init__(
        self,
        level_ids: Sequence[str],
        reps: int,
        seed: int,
        runner: Any = None,
        chunk: int = 96,
        level_texts: dict[str, str] | None = None,
        store: Any = None,
        level_reps: dict[str, int] | None = None,
        bases: dict[str, str] | None = None,
    ) -> None:
        if reps < 1:
            raise BadInput(f"--sim-reps {reps}: must be >= 1")
        self.level_ids = list(level_ids)
        #: simulated runs per candidate of each level (``reps`` unless allotted fewer)
        self.level_reps = {lv: int((level_reps or {}).get(lv, reps)) for lv in self.level_ids}
        if min(self.level_reps.values()) < 1:
            raise BadInput(f"simulation bank: runs per level {self.level_reps}: must be >= 1")
        #: (L,) real runs of each level along the R axis of :meth:`stats`
        self.rep_counts = np.array([self.level_reps[lv] for lv in self.level_ids])
        base_of = {lv: (bases or {}).get(lv, lv) for lv in self.level_ids}
        names = list(dict.fromkeys(base_of.values()))
        #: (L,) index of each level's base level (levels of one base pool their dispersion)
        self.groups = np.array([names.index(base_of[lv]) for lv in self.level_ids])
        self.r_max = int(self.rep_counts.max())
        #: TOML text of levels that are not bundled (study trials), by id
        self.level_texts = dict(level_texts or {})
        levels = {lv: task_level(lv, self.level_texts.get(lv)) for lv in self.level_ids}
        self.n_probes = max(max(len(levels[lv].probes), 1) for lv in self.level_ids)
        #: levels simulated in one batch share a value: their base level and what the
        #: model sees of them (analysis.fit.level_group)
        self._group_of = {lv: (base_of[lv], variant_key(levels[lv])) for lv in self.level_ids}
        self.reps = int(reps)
        self.seed = int(seed)
        self.seeds = {lv: crn_seeds(lv, self.level_reps[lv], seed) for lv in self.level_ids}
        self.runner = runner
        self.chunk = chunk
        self.store = store
        self._keys = (
            {
                lv: store.key(lv, levels[lv].content_hash, self.seeds[lv], LATTICE)
                for lv in self.level_ids
            }
            if store is not None
            else {}
        )
        #: per level: lattice point -> ((R, S) counts, (R,) drift, (R, Q_level, 2) parts)
        self._by_level: dict[str, dict[Any, tuple[np.ndarray, ...]]] = {
            lv: (store.load(self._keys[lv]) if store is not None else {}) for lv in self.level_ids
        }
        self._new: dict[str, dict[Any, tuple[np.ndarray, ...]]] = {lv: {} for lv in self.level_ids}
        #: points read from the store, summed over levels
        self.n_loaded_points = sum(len(v) for v in self._by_level.values())
        self._cache: dict[tuple[int, int] | None, np.ndarray] = {}
        self._drift: dict[tuple[int, int] | None, np.ndarray] = {}
        self._parts: dict[tuple[int, int] | None, np.ndarray] = {}
        self.n_simulated_runs = 0
        self.sim_seconds = 0.0

    def __len__(self) -> int:
        return len(self._cache)

    def ensure(self, indices: Sequence[tuple[int, int] | None]) -> None:
        wanted = list(dict.fromkeys(i for i in indices if i not in self._cache))
        if not wanted:
            return
        t0 = time.perf_counter()
        missing = {lv: [i for i in wanted if i not in self._by_level[lv]] for lv in self.level_ids}
        plan = plan_tasks(missing, self._group_of, self.level_reps, self.chunk * self.reps)
        if plan:
            tasks = [
                [
                    (lv, [point_of(i) for i in part], self.seeds[lv], self.level_texts.get(lv))
                    for lv, part in items
                ]
                for items in plan
            ]
            if self.runner is None:
                results = [simulate_group_task(t) for t in tasks]
            else:
                results = self.runner.map(simulate_group_task, tasks)
            for items, per_item in zip(plan, results, strict=True):
                for (lv, part), (st, dr, pp) in zip(items, per_item, strict=True):
                    for j, idx in enumerate(part):
                        entry = (st[j], dr[j], pp[j])
                        self._by_level[lv][idx] = entry
                        self._new[lv][idx] = entry
                    self.n_simulated_runs += len(part) * self.level_reps[lv]
            self.sim_seconds += time.perf_counter() - t0
        for idx in wanted:
            per = [self._by_level[lv][idx] for lv in self.level_ids]
            counts = np.zeros((len(per), self.r_max, len(STATS)), dtype=np.int64)
            drift = np.full((len(per), self.r_max), np.nan)
            parts = np.full((len(per), self.r_max, self.n_probes, 2), np.nan)
            for li, e in enumerate(per):
                r = e[0].shape[0]
                counts[li, :r] = e[0]
                drift[li, :r] = e[1]
                parts[li, :r, : e[2].shape[1]] = e[2]
            self._cache[idx] = counts
            self._drift[idx] = drift
            self._parts[idx] = parts

    def save(self) -> int:
        """Write the points simulated since the last save to the store; returns how many."""
        if self.store is None:
            return 0
        n = 0
        for lv in self.level_ids:
            if self._new[lv]:
                self.store.save(self._keys[lv], self._new[lv])
                n += len(self._new[lv])
                self._new[lv] = {}
        return n

    def precompute_lattice(self) -> None:
        """Simulate every lattice point (and the baseline) in large batches.

        Worth it when many participants are fitted with one bank (recovery): each
        fit is then a lookup, and the batches are large enough to run at full speed.
        """
        pts: list[tuple[int, int] | None] = [
            (a, b) for a in range(LATTICE + 1) for b in range(LATTICE + 1)
        ]
        self.ensure([*pts, None])

    def stats(self, indices: Sequence[tuple[int, int] | None]) -> np.ndarray:
        self.ensure(indices)
        return np.stack([self._cache[i] for i in indices])

    def drift(self, indices: Sequence[tuple[int, int] | None]) -> np.ndarray:
        """(M, L, R) drift excursions (px; NaN on levels without drift) of the cached runs."""
        self.ensure(indices)
        return np.stack([self._drift[i] for i in indices])

    def parts(self, indices: Sequence[tuple[int, int] | None]) -> np.ndarray:
        """(M, L, R, Q, 2) peak-end parts of the probe answers of the cached runs (NaN: none)."""
        self.ensure(indices)
        return np.stack([self._parts[i] for i in indices])


@dataclass
class Observed:
    """A participant's data: ``counts[level_id]`` is (n_runs, len(STATS)),
    ``drift[level_id]`` the (n_runs,) drift excursions of the same runs (NaN: none),
    ``ratings[level_id]`` their probe ratings."""

    participant: str
    counts: dict[str, np.ndarray]
    run_ids: list[int] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    drift: dict[str, np.ndarray] = field(default_factory=dict)
    #: ``ratings[level_id]``: (n_runs, Q) 1-7 ratings of the same runs by probe index
    #: (the probe's position in the level's probes; NaN: not asked or not answered)
    ratings: dict[str, np.ndarray] = field(default_factory=dict)
    #: TOML text of levels that are not bundled (study trials), by id
    level_texts: dict[str, str] = field(default_factory=dict)
    #: synthetic participants only: (n_runs, Q, 2) peak-end parts of their own answers
    parts: dict[str, np.ndarray] = field(default_factory=dict)
    #: readable names of study trial levels (``a_cone_marked_light · drift=on · input_noise=weak``)
    labels: dict[str, str] = field(default_factory=dict)
    #: base level of each study trial level (a level missing here is its own base)
    bases: dict[str, str] = field(default_factory=dict)

    def label(self, level_id: str) -> str:
        """The level's readable name: its trial label, else its id."""
        return self.labels.get(level_id, level_id)

    @property
    def runs(self) -> dict[str, int]:
        """Observed runs per level."""
        return {lv: int(c.shape[0]) for lv, c in self.counts.items()}

    @property
    def n_ratings(self) -> int:
        return int(sum(np.isfinite(r).sum() for r in self.ratings.values()))

    @property
    def n_counts(self) -> int:
        return int(sum(c.size for c in self.counts.values()))

    @property
    def n_drift(self) -> int:
        """Finite drift excursions (what the drift term scores)."""
        return int(sum(np.isfinite(d).sum() for d in self.drift.values()))

    @property
    def level_ids(self) -> list[str]:
        return list(self.counts)
