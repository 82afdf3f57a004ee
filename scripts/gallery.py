"""The documentation's gallery: one GIF per main pairing, by ``cone-eval render``.

    python scripts/gallery.py                 # -> docs/gallery/*.gif (about 40 s)
    python scripts/gallery.py --out DIR --seed 3

Each GIF is one episode of a few arrivals at the paper's parameters, drawn small
(``--size 320``, at most ``--max-frames 150`` frames) so that each file stays a few
hundred KB. The seed is that of ``cone-eval run`` trial 0 with the same ``--seed``, so
every pairing meets the same arrival angles.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# (file stem, defender, attacker, caption): the pairings of the paper's comparison and
# the learned challengers against the analytic policy of the other role
PAIRINGS: tuple[tuple[str, str, str, str], ...] = (
    ("analytic-vs-analytic", "analytic", "analytic", "the paper's analytic pair"),
    ("pure-pursuit-vs-analytic", "pure-pursuit", "analytic", "the paper's pure-pursuit baseline"),
    ("learned-vs-analytic", "learned", "analytic", "the learned defender (CMA-ES)"),
    ("analytic-vs-learned", "analytic", "learned", "the learned attacker (CMA-ES)"),
)


def render_command(
    defender: str,
    attacker: str,
    out: Path,
    *,
    attackers: int,
    seed: int,
    size: int,
    max_frames: int,
) -> list[str]:
    """The ``cone-eval render`` command line of one GIF (run with this interpreter)."""
    return [
        sys.executable, "-m", "cone_env.cli", "render",
        "--defender", defender, "--attacker", attacker,
        "--attackers", str(attackers), "--seed", str(seed),
        "--size", str(size), "--max-frames", str(max_frames),
        "--out", str(out), "--quiet",
    ]  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "gallery", help="output folder")
    ap.add_argument("--attackers", type=int, default=3, help="arrivals per episode")
    ap.add_argument("--seed", type=int, default=0, help="episode seed")
    ap.add_argument("--size", type=int, default=320, help="drawing size in pixels")
    ap.add_argument("--max-frames", type=int, default=150, help="frames per GIF at most")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    for stem, defender, attacker, caption in PAIRINGS:
        out = args.out / f"{stem}.gif"
        cmd = render_command(
            defender, attacker, out, attackers=args.attackers, seed=args.seed,
            size=args.size, max_frames=args.max_frames,
        )  # fmt: skip
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, cwd=ROOT)
        kb = out.stat().st_size / 1024
        print(f"{out}: {caption}, {kb:.0f} KB, {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
