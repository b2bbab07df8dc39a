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
from soclab.common.clock import TICK_HZ
from soclab.common.seeding import stream_seed
from soclab.levels.engine import Observation
from soclab.levels.level import Level
from soclab.model.agent import SoCAgent
from soclab.model.params import ModelParams
from soclab.model.run_loop import LevelRun, answer_probes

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
    #: The model's last probe answer (:func:`model.run_loop.answer_probes`); None for a person.
    last_probe: dict | None = None

    def model(self, level: Level, seed: int) -> SoCAgent | None:
        """The model that steps with the engine in this level's run (None: no model)."""
        return None

    def level_started(self, run: LevelRun, seed: int) -> None:
        return None

    def steer(self, obs: Observation, held: set[int]) -> None:
        return None

    def probe_answer(self, scale: str, probe: str | None = None) -> float | None:
        return None


class _InjectingAgent:
    """Turns a desired steering input per tick into key down/up events."""

    automatic = True
    last_probe: dict | None = None

    def model(self, level: Level, seed: int) -> SoCAgent | None:
        return None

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
            1, reaction_ticks=round(reaction_ms / 1000 * TICK_HZ), noise=noise, seed=s
        )
        self._bot = self._make(self._seed)
        self._rng = np.random.Generator(np.random.PCG64(stream_seed(self._seed, 0)))

    def level_started(self, run: LevelRun, seed: int) -> None:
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
    """The SoC model (model.agent) playing through the app.

    Its :class:`SoCAgent` steps in the app's :class:`~soclab.model.run_loop.LevelRun`, so
    the app stores its internals, events and probe answers as ``simulate`` does; its
    keys reach the engine through the app's keyboard state, as a person's do.
    """

    name = "model"

    def __init__(self, params: ModelParams, seed: int) -> None:
        self.params = params
        self._run: LevelRun | None = None

    def model(self, level: Level, seed: int) -> SoCAgent:
        return SoCAgent(level, self.params, [seed])

    def level_started(self, run: LevelRun, seed: int) -> None:
        self._run = run

    def decide(self, obs: Observation) -> int:
        return int(self._run.decide()[0])

    def probe_answer(self, scale: str, probe: str | None = None) -> float:
        """The model's retrospective judgement of the period the probe asks about, on the
        scale (docs/design.md §4.6); the whole answer is kept in ``last_probe``."""
        run = self._run
        ((_, answer),) = answer_probes(run.agent, [(0, str(probe))], run.engine.tick, scale)
        self.last_probe = answer
        return answer["rating"]
