"""The pygame renderer through the envs: rgb_array frames, human mode, PNG export."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from PIL import Image

import cone_env

DEFENDER_RGB = np.array([30, 90, 200])
ATTACKER_RGB = np.array([210, 40, 40])


def _has_colour(frame: np.ndarray, rgb: np.ndarray, tol: int = 12) -> bool:
    return bool((np.abs(frame.astype(int) - rgb).max(axis=-1) <= tol).any())


def _steps(env, n: int, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(n):
        if not env.agents:
            return
        act = {"defender": rng.uniform(-1, 1, 2).astype(np.float32)}
        xa = env.game.xa[0]
        act["attacker"] = (-xa / np.linalg.norm(xa)).astype(np.float32)  # straight in
        env.step(act)


def test_rgb_array_frames_are_images_that_follow_the_game() -> None:
    env = cone_env.parallel_env(render_mode="rgb_array", num_attackers=3)
    env.reset(seed=1)
    f0 = env.render()
    assert isinstance(f0, np.ndarray) and f0.dtype == np.uint8
    assert f0.ndim == 3 and f0.shape[2] == 3 and f0.shape[0] >= 64 and f0.shape[1] >= 64
    assert f0.flags.c_contiguous and f0.flags.writeable
    assert _has_colour(f0, DEFENDER_RGB) and _has_colour(f0, ATTACKER_RGB)
    frames = [f0]
    for _ in range(4):
        _steps(env, 25)
        frames.append(env.render())
    for a, b in itertools.pairwise(frames):
        assert a.shape == b.shape
        assert (a != b).any(), "the frame did not change while the players moved"
    # rendering does not change the game
    state = env.state().copy()
    env.render()
    np.testing.assert_array_equal(env.state(), state)
    env.close()


def test_aec_rgb_array_and_finished_episode() -> None:
    env = cone_env.env(render_mode="rgb_array", num_attackers=1, max_engagement_time=0.5)
    env.reset(seed=2)
    f0 = env.render()
    while env.agents:
        _, _, term, trunc, _ = env.last()
        env.step(None if term or trunc else np.zeros(2, np.float32))
    f1 = env.render()  # after the last engagement: no active attacker
    assert f1.shape == f0.shape and f1.dtype == np.uint8
    assert (f0 != f1).any()
    env.close()


def test_human_mode_returns_none() -> None:
    env = cone_env.parallel_env(render_mode="human", num_attackers=2)
    env.reset(seed=3)
    assert env.render() is None
    _steps(env, 5)
    assert env.render() is None
    env.close()
    env.close()  # closing twice is harmless


def test_mid_episode_frame_to_png(tmp_path) -> None:
    env = cone_env.parallel_env(render_mode="rgb_array", num_attackers=2)
    env.reset(seed=4)
    _steps(env, 60)
    frame = env.render()
    out = tmp_path / "frame.png"
    Image.fromarray(frame).save(out)
    assert out.stat().st_size > 1000
    back = np.asarray(Image.open(out).convert("RGB"))
    np.testing.assert_array_equal(back, frame)
    env.close()


@pytest.mark.parametrize("phi", [0.05, math.pi / 2, 2.5, 3.1])
def test_other_cones_render(phi: float) -> None:
    env = cone_env.parallel_env(render_mode="rgb_array", phi=phi, num_attackers=2)
    env.reset(seed=5)
    f = env.render()
    assert f.dtype == np.uint8 and f.ndim == 3 and f.shape[2] == 3
    assert 64 <= f.shape[0] <= 1000 and 64 <= f.shape[1] <= 1000
    _steps(env, 10)
    assert (env.render() != f).any()
    env.close()


def test_render_after_close_reopens() -> None:
    env = cone_env.parallel_env(render_mode="rgb_array")
    env.reset(seed=6)
    a = env.render()
    env.close()
    b = env.render()
    np.testing.assert_array_equal(a, b)
    env.close()


def test_render_without_a_mode_warns_and_returns_none() -> None:
    env = cone_env.parallel_env()
    env.reset(seed=7)
    with pytest.warns(UserWarning, match="render_mode"):
        assert env.render() is None
