"""Gymnasium environment: one ship of the batched engine, for RL tooling and checks.

``gymnasium.make("soclab/Moonlander-v0", level="a")`` after ``import levels.env``
(or ``gymnasium.make("soclab.levels.env:soclab/Moonlander-v0")``). Actions are
``Discrete(3)``: 0 none, 1 left, 2 right. The observation is a flat float32
vector of what is visible — the same content as :class:`levels.engine.Observation`:

* ship x relative to the field centre (px);
* wall_left and wall_right x relative to the ship at each sampled row;
* up to ``MAX_OBSTACLES`` nearest visible obstacles as (dx, dy, r, present);
* the marker colour code at each sampled row.

The reward is −1 per crash. The drift never appears in the observation; it is in
``info["drift"]`` for logging only, as docs/design.md §3 requires.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from soclab.common.clock import TICK_HZ
from soclab.levels.engine import Engine, Observation
from soclab.levels.level import Level
from soclab.levels.registry import load_level
from soclab.levels.render import Renderer, to_rgb_array

MAX_OBSTACLES = 4
ACTION_TO_INPUT = np.array([0, -1, 1], dtype=np.int64)


def flatten_observation(obs: Observation, level: Level, i: int = 0) -> np.ndarray:
    """Ship i's observation as the env's flat float32 vector."""
    parts = [
        np.array([obs.x[i] - level.width / 2]),
        obs.wall_left[i],
        obs.wall_right[i],
    ]
    slots = np.zeros((MAX_OBSTACLES, 4))
    mask = obs.obstacle_mask[i]
    if mask.any():
        found = obs.obstacles[i][mask]
        order = np.argsort(np.hypot(found[:, 0], found[:, 1]), kind="stable")[:MAX_OBSTACLES]
        slots[: len(order), :3] = found[order]
        slots[: len(order), 3] = 1.0
    parts += [slots.ravel(), obs.marker[i].astype(float)]
    bound = 4 * max(level.width, level.fov + level.view_above)
    return np.clip(np.concatenate(parts), -bound, bound).astype(np.float32)


class MoonlanderEnv(gym.Env):
    """A single-ship Moonlander episode on one level."""

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": TICK_HZ}

    def __init__(
        self,
        level: str | Level = "a_cone_marked_light",
        render_mode: str | None = None,
        input_noise: bool | None = None,
    ) -> None:
        self.level = level if isinstance(level, Level) else load_level(level)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']}, got {render_mode!r}"
            )
        self.render_mode = render_mode
        self.engine = Engine(self.level, 1, input_noise=input_noise)
        size = 1 + 2 * len(self.engine.rows_dy) + 4 * MAX_OBSTACLES + len(self.engine.rows_dy)
        bound = 4 * max(self.level.width, self.level.fov + self.level.view_above)
        self.observation_space = spaces.Box(-bound, bound, shape=(size,), dtype=np.float32)
        self.action_space = spaces.Discrete(3)
        self._renderer: Renderer | None = None
        self._window: Any = None
        self._clock: Any = None
        self._flash = 0
        self._obs: Observation | None = None

    def reset(
        self, *, seed: int | None = None, options: dict | None = None
    ) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        # The ship's disturbance seed comes from the env's np_random, itself seeded by `seed`.
        ship_seed = int(self.np_random.integers(0, 2**63 - 1))
        self._obs = self.engine.reset([ship_seed])
        self._flash = 0
        if self.render_mode == "human":
            self.render()
        return flatten_observation(self._obs, self.level), {"seed": ship_seed, "events": []}

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict]:
        if not self.action_space.contains(action):
            raise ValueError(f"action must be 0, 1 or 2, got {action!r}")
        res = self.engine.step(ACTION_TO_INPUT[int(action)][None])
        self._obs = self.engine.observe()
        self._flash = 12 if res.crash[0] else max(0, self._flash - 1)
        info = {
            "events": res.events(0),
            "drift": float(res.drift[0]),
            "crashes": int(self.engine.crashes[0]),
            "tick": res.tick,
        }
        if self.render_mode == "human":
            self.render()
        reward = -1.0 if res.crash[0] else 0.0
        return (
            flatten_observation(self._obs, self.level),
            reward,
            bool(res.terminated[0]),
            bool(res.truncated[0]),
            info,
        )

    def render(self) -> np.ndarray | None:
        if self.render_mode is None or self._obs is None:
            return None
        import pygame

        if self._renderer is None:
            self._renderer = Renderer(self.level)
        surf = self._renderer.draw(
            float(self.engine.x[0]),
            float(self.engine.y[0]),
            crashes=int(self.engine.crashes[0]),
            crash_flash=self._flash > 0,
            suspended=bool(self._obs.suspended[0]),
            tick=self.engine.tick,
        )
        if self.render_mode == "rgb_array":
            return to_rgb_array(surf)
        if self._window is None:
            pygame.display.init()
            self._window = pygame.display.set_mode(self._renderer.size)
            pygame.display.set_caption(f"soclab — {self.level.title}")
            self._clock = pygame.time.Clock()
        self._window.blit(surf, (0, 0))
        pygame.event.pump()
        pygame.display.flip()
        self._clock.tick(self.metadata["render_fps"])
        return None

    def close(self) -> None:
        if self._window is not None:
            import pygame

            pygame.display.quit()
            self._window = None


ENV_ID = "soclab/Moonlander-v0"
if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="soclab.levels.env:MoonlanderEnv", max_episode_steps=None)
