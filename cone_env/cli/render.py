"""``cone-eval render``: an animation (GIF/MP4) of one episode."""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

from gymnasium.error import DependencyNotInstalled

from cone_env.params import GameParams

if TYPE_CHECKING:
    pass

from cone_env.cli.args import (
    UserError,
    _game_params,
)
from cone_env.cli.io import (
    _bar,
    _check_output,
    _check_size,
    _make_policies,
    _output,
)


def cmd_render(args: argparse.Namespace) -> int:
    """``cone-eval render``."""
    out = Path(args.out)
    ext = out.suffix.lower()
    if ext not in (".gif", ".mp4"):
        raise UserError(f"--out {out}: the file name must end in .gif or .mp4")
    try:
        import imageio.v3 as iio
    except ImportError:
        raise UserError('rendering needs imageio: pip install "cone-env[render]"') from None
    if ext == ".mp4":
        try:
            import imageio_ffmpeg  # noqa: F401
        except ImportError:
            raise UserError(
                "writing MP4 needs imageio-ffmpeg: pip install imageio-ffmpeg "
                '(or "cone-env[render]"), or write a .gif'
            ) from None
    params = _game_params(args)
    _check_size(params)
    _check_output(args.out, "--out")
    pol_d, pol_a = _make_policies(args.defender, args.attacker, params, args.trust_model)
    from cone_env.core import trial_seeds
    from cone_env.render import Renderer

    try:
        renderer = Renderer(params, "rgb_array", fps=args.fps, size=args.size)
    except DependencyNotInstalled as e:  # pygame missing
        raise UserError(str(e)) from None
    game_seed = trial_seeds(args.seed, 1)[0]
    every = args.every
    if every is None:  # a first, cheap pass without drawing counts the steps
        with _bar(args, params.num_attackers, "simulating") as bar:
            steps = _play(params, pol_d, pol_a, game_seed, None, bar)
        every = max(1, math.ceil(steps / args.max_frames))
    n_frames = 0
    with _bar(args, params.num_attackers, "rendering") as bar, _output(args.out) as tmp:
        if ext == ".gif":
            writer = iio.imopen(tmp, "w", plugin="pillow")
            kw: dict[str, Any] = {"duration": 1000.0 / args.fps, "loop": 0, "is_batch": False}
        else:
            import imageio.v2 as iio2

            writer = iio2.get_writer(
                tmp,
                format="FFMPEG",
                mode="I",
                fps=args.fps,
                codec="libx264",
                quality=7,
                macro_block_size=1,
                ffmpeg_log_level="error",
            )
            kw = {}

        def sink(img: Any) -> None:
            nonlocal n_frames
            if ext == ".gif":
                writer.write(img, **kw)
            else:
                writer.append_data(_even(img))
            n_frames += 1

        try:
            steps = _play(params, pol_d, pol_a, game_seed, (renderer, every, sink, args.fps), bar)
        finally:
            writer.close()
            renderer.close()
    print(
        f"wrote {out}: {n_frames} frames (one every {every} of {steps} steps, {args.fps} fps), "
        f"{args.defender} vs {args.attacker}, {params.num_attackers} arrivals, seed {args.seed}"
    )
    return 0


def _even(img: Any) -> Any:
    """Pad a frame to even width and height (H.264 needs them)."""
    import numpy as np

    h, w = img.shape[:2]
    return np.pad(img, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")


def _play(
    params: GameParams,
    pol_d: Any,
    pol_a: Any,
    game_seed: int,
    render: tuple[Any, int, Any, int] | None,
    bar: Any,
) -> int:
    """Play one episode in a batch of one and return its number of steps; with ``render =
    (renderer, every, sink, fps)`` send ``sink`` a frame every ``every`` steps and at each
    engagement's end (the last frame held one second). Deterministic in ``game_seed``."""
    from cone_env.core import BatchGame
    from cone_env.policy import policy_seeds

    game = BatchGame(params, 1)
    game.reset([game_seed])
    pol_d.reset(1, policy_seeds([game_seed], "defender"))
    pol_a.reset(1, policy_seeds([game_seed], "attacker"))
    renderer: Any = None
    if render is not None:
        renderer, every, sink, fps = render
        renderer.reset(game)
        sink(renderer.render(game))
    steps = 0
    while not game.done[0]:
        obs_d, obs_a = game.observe()
        res = game.step(pol_d.act(obs_d), pol_a.act(obs_a))
        steps += 1
        ended = bool(res.event[0])
        if renderer is not None:
            renderer.record(game, res)
            if steps % every == 0 or ended:
                img = renderer.render(game)
                for _ in range(fps if game.done[0] else 1):
                    sink(img)
        if ended:
            bar.update(1)
    return steps
