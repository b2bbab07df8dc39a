"""The Gymnasium wrapper passes the env checker on every bundled level."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import soclab.levels.env  # noqa: F401  (registers soclab/Moonlander-v0)
from gymnasium.utils.env_checker import check_env
from soclab.levels.registry import bundled_levels


@pytest.mark.parametrize("level_id", list(bundled_levels()))
def test_check_env_passes(level_id):
    env = gym.make("soclab/Moonlander-v0", level=level_id, render_mode="rgb_array")
    check_env(env.unwrapped)
    env.close()


def test_seeded_episodes_repeat_frames_exactly():
    def episode(seed):
        env = gym.make("soclab/Moonlander-v0", level="c", render_mode="rgb_array")
        obs, _ = env.reset(seed=seed)
        rng = np.random.Generator(np.random.PCG64(0))
        frames, observations = [], [obs]
        for t in range(400):
            obs, _, term, trunc, info = env.step(int(rng.integers(0, 3)))
            observations.append(obs)
            if t % 50 == 0:
                frames.append(env.render())
            assert "drift" in info and not term and not trunc
        env.close()
        return np.array(frames), np.array(observations)

    f1, o1 = episode(4)
    f2, o2 = episode(4)
    assert np.array_equal(f1, f2) and np.array_equal(o1, o2)


def test_episode_ends_with_terminated_and_crash_reward():
    env = gym.make("soclab/Moonlander-v0", level="b")
    env.reset(seed=0)
    total, done = 0.0, False
    while not done:
        _, reward, term, trunc, _ = env.step(0)
        total += reward
        done = term or trunc
    assert term and total == -1.0  # the passive ship hits the one formation (centre obstacle)
