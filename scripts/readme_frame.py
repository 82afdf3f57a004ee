"""Render the README's frame: analytic defender vs analytic attacker, mid-episode,
at the moment of the first sensing of the second engagement (the Apollonius
circle is drawn).

    python scripts/readme_frame.py [--out docs/frame.png] [--seed 3]
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np

import cone_env
from cone_env.registry import make_policy


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--out", type=Path, default=Path("docs/frame.png"))
    ap.add_argument("--seed", type=int, default=3)
    args = ap.parse_args()
    env = cone_env.parallel_env(render_mode="rgb_array", num_attackers=6)
    obs, _ = env.reset(seed=args.seed)
    pol = {r: make_policy("analytic", r, env.params) for r in env.possible_agents}
    for q in pol.values():
        q.reset(1, [args.seed])
    frame = None
    while env.agents:
        acts = {a: pol[a].act(obs[a][None])[0] for a in env.agents}
        obs, _, _, _, info = env.step(acts)
        # stop a few steps after the attacker of the third engagement senses the defender
        if info["defender"]["engagement"] >= 2 and obs["attacker"][4] > 0.5:
            for _ in range(25):
                obs, *_ = env.step({a: pol[a].act(obs[a][None])[0] for a in env.agents})
            frame = env.render()
            break
    if frame is None:
        frame = env.render()
    import imageio.v3 as iio

    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_suffix(".tmp.png")
    iio.imwrite(tmp, np.asarray(frame))
    os.replace(tmp, args.out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
