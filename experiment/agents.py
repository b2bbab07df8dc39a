"""Who presses the keys in the app: a person, the scripted bot, or the model.

Simulated participants do not bypass the app. They *post key events* into pygame's
event queue, which the app reads exactly as it reads a real keyboard, so the whole
path from key press to database is exercised without a person (and pilots can be
rehearsed). ``pygame.key.get_pressed()`` ignores posted events, which is why the app
keeps its own key state from KEYDOWN/KEYUP events.
"""

from __future__ import annotations

import numpy as np
import pygame
from soclab.levels.engine import Observation

LEFT_KEYS = (pygame.K_LEFT, pygame.K_a)
RIGHT_KEYS = (pygame.K_RIGHT, pygame.K_d)


def post_key(key: int, down: bool) -> None:
    """Post a synthetic key event, marked as injected for the log."""
    kind = pygame.KEYDOWN if down else pygame.KEYUP
    pygame.event.post(
        pygame.event.Event(kind, key=key, mod=0, unicode="", scancode=0, injected=True)
    )


class KeyboardAgent:
    """A person at the keyboard: nothing is injected."""

    name = "keyboard"
    automatic = False
    last_probe: dict | None = None

    def internals(self) -> dict | None:
        return None

    def model_events(self) -> list[dict]:
        return []

    def steer(self, obs: Observation, held: set[int]) -> None:
        return None

    def probe_answer(self, scale: str, probe: str | None = None) -> float | None:
        return None

    def level_started(self, level, seed: int) -> None:
        return None


class _InjectingAgent:
    """Turns a desired steering input per tick into key down/up events."""

    automatic = True
    last_probe: dict | None = None

    def internals(self) -> dict | None:
        return None

    def model_events(self) -> list[dict]:
        return []

    def steer(self, obs: Observation, held: set[int]) -> None:
        u = self.decide(obs)
        want_left, want_right = u < 0, u > 0
        has_left = any(k in held for k in LEFT_KEYS)
        has_right = any(k in held for k in RIGHT_KEYS)
        if has_left and not want_left:
            post_key(pygame.K_LEFT, False)
        if has_right and not want_right:
            post_key(pygame.K_RIGHT, False)
        if want_left and not has_left:
            post_key(pygame.K_LEFT, True)
        if want_right and not has_right:
            post_key(pygame.K_RIGHT, True)

    def decide(self, obs: Observation) -> int:  # pragma: no cover - abstract
        raise NotImplementedError


class BotAgent(_InjectingAgent):
    """The look-ahead bot with a human-like reaction delay and a little noise."""

    name = "bot"

    def __init__(self, seed: int, reaction_ms: float = 250.0, noise: float = 0.01) -> None:
        from soclab.experiment.bot import LookAheadBot

        self._seed = np.random.SeedSequence([seed, 1])
        self._make = lambda s: LookAheadBot(
            1, reaction_ticks=round(reaction_ms / 1000 * 60), noise=noise, seed=s
        )
        self._bot = self._make(self._seed)
        self._rng = np.random.Generator(np.random.PCG64(self._seed.spawn(1)[0]))

    def level_started(self, level, seed: int) -> None:
        self._bot = self._make(np.random.SeedSequence([seed, 2]))

    def decide(self, obs: Observation) -> int:
        return int(self._bot.act(obs)[0])

    def probe_answer(self, scale: str, probe: str | None = None) -> float:
        """A plausible rating: the bot feels in control most of the time."""
        return (
            float(self._rng.integers(4, 8))
            if scale == "1-7"
            else float(self._rng.integers(50, 101))
        )


class ModelAgent(_InjectingAgent):
    """The SoC model (model.agent) playing through the app, answering probes from HL SoC."""

    name = "model"

    def __init__(self, params, seed: int) -> None:
        self.params = params
        self._agent = None
        self._seed = seed

    def level_started(self, level, seed: int) -> None:
        from soclab.model.agent import SoCAgent

        self._agent = SoCAgent(level, self.params, [seed])

    def decide(self, obs: Observation) -> int:
        return int(self._agent.act(obs)[0])

    def probe_answer(self, scale: str, probe: str | None = None) -> float:
        """The model's retrospective judgement of the period the probe asks about, on the
        scale (docs/design.md §4.6): the whole trial for an end-of-trial or end-of-level
        question, else the time since the previous probe; the raw LL/HL SoC and the
        judgement go with the answer."""
        from soclab.model.agent import TRIAL_PROBES

        scope = "trial" if probe in TRIAL_PROBES else "since_last"
        answer = self._agent.answer_probe(scale=scale, scope=scope)
        first = {k: np.asarray(v).ravel()[0] for k, v in answer.items() if k != "scale"}
        self.last_probe = {
            k: (None if np.isnan(first[k]) else float(first[k]))
            for k in ("ll_soc", "hl_soc", "judgement")
        }
        return float(first["rating"])

    def model_events(self) -> list[dict]:
        """This tick's CCL events (strategy selected, action field rebuilt)."""
        return [
            {k: v for k, v in ev.items() if k not in ("tick", "agent")}
            for ev in self._agent.events()
        ]

    def internals(self) -> dict:
        """The model's state this tick (docs/design.md §4.5), for the model_frame rows."""
        from soclab.model.agent import SoCAgent

        raw = self._agent.internals()
        out = {
            k: np.asarray(raw[k]).ravel()[0]
            for k in ("ll_soc", "hl_soc", "k", "f", "pi", "drift_estimate", "goal_x", "field_size")
        }
        code = int(np.asarray(raw["strategy"]).ravel()[0])
        out["strategy"] = SoCAgent.strategy_name(code) if code >= 0 else None
        return out
