"""The setups of the paper study and their seeds: the 10 model conditions per noise and
CCL setting (docs/design.md §4.4), the run seed of (level, seed index), and the traced
example runs of the dynamics figure.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from soclab.analysis.paper.constants import (
    CCL_CHOICES,
    KS,
    NOISE_CHOICES,
    NOISE_SETTINGS,
    THRESHOLDS,
    setting_key,
)
from soclab.common.errors import BadInput
from soclab.model.params import ModelParams


@dataclass(frozen=True)
class Condition:
    """One model setup of the grid: a name for tables and figures, and its parameters."""

    name: str
    params: ModelParams
    noise: str = "on"  # the study's noise setting this setup belongs to ("off" or "on")
    ccl: str = "compas"  # its CCL setting ("compas" or "paper")

    @property
    def is_baseline(self) -> bool:
        return not self.params.uses_ccl

    @property
    def setting(self) -> str:
        """The key of its (noise, CCL) setting (``constants.setting_key``)."""
        return setting_key(self.noise, self.ccl)


def paper_conditions(
    ks: Sequence[float] = KS,
    thresholds: Sequence[float] = THRESHOLDS,
    *,
    noise: bool = True,
    ccl: str = "compas",
) -> list[Condition]:
    """Baseline first, then K × threshold with K varying slowest (the paper's 10 setups).

    ``noise=False`` runs every setup as ``ModelParams.without_noise()`` (the noise
    setting "off"); ``True`` with the default noise ("on"). ``ccl="paper"`` runs them
    as ``ModelParams.without_compas_ccl()`` (the baseline has no CCL, so it is the
    same agent in both CCL settings).
    """
    if ccl not in CCL_CHOICES["both"]:
        raise BadInput(f"paper: --ccl must be one of {', '.join(CCL_CHOICES)}, got {ccl!r}")
    label = "on" if noise else "off"

    def setup(params: ModelParams) -> ModelParams:
        params = params if noise else params.without_noise()
        return params if ccl == "compas" else params.without_compas_ccl()

    out = [Condition("baseline", setup(ModelParams.baseline()), label, ccl)]
    for k in ks:
        for t in thresholds:
            params = setup(ModelParams.full(k=k, threshold=t))
            out.append(Condition(f"K={k:g} T={t:g}", params, label, ccl))
    return out


def noise_settings(choice: str) -> tuple[str, ...]:
    """The settings ``--noise CHOICE`` runs ("both" → ("off", "on")); BadInput otherwise."""
    if choice not in NOISE_CHOICES:
        raise BadInput(f"paper: --noise must be one of {', '.join(NOISE_CHOICES)}, got {choice!r}")
    return NOISE_CHOICES[choice]


def ccl_settings(choice: str) -> tuple[str, ...]:
    """The settings ``--ccl CHOICE`` runs ("both" → ("compas", "paper")); BadInput otherwise."""
    if choice not in CCL_CHOICES:
        raise BadInput(f"paper: --ccl must be one of {', '.join(CCL_CHOICES)}, got {choice!r}")
    return CCL_CHOICES[choice]


def study_conditions(
    settings: Sequence[str] = NOISE_SETTINGS, ccls: Sequence[str] = ("compas",)
) -> list[Condition]:
    """The 10 setups once per CCL and noise setting: CCL settings in the order of ``ccls``,
    within each the noise settings in the order of ``settings``."""
    return [
        c
        for ccl in ccls
        for noise in settings
        for c in paper_conditions(noise=noise == "on", ccl=ccl)
    ]


def run_seed(master: int, level_index: int, seed_index: int) -> int:
    """The run seed of (level, seed index): a 63-bit int from SeedSequence(master, key)."""
    ss = np.random.SeedSequence(int(master), spawn_key=(int(level_index), int(seed_index)))
    return int(ss.generate_state(1, np.uint64)[0] >> np.uint64(1))


@dataclass
class Example:
    """A fully traced run for the dynamics figure (re-simulated alone: same seed, same run)."""

    panel: str
    level_id: str
    condition: str
    params: ModelParams
    seed: int
    result: Any
    level: Any
    run_id: int | None = None
    change_times: np.ndarray = field(default_factory=lambda: np.zeros(0))
    noise: str = "on"
    ccl: str = "compas"
