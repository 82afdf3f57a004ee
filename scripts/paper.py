"""Every experiment of the paper, theory and full dynamics: a thin wrapper of ``cone-eval paper``.

python scripts/paper.py --out results/paper            # full size (long)
python scripts/paper.py --out /tmp/paper_quick --quick  # smoke test

Takes exactly the arguments of ``cone-eval paper`` (see ``--help``).
"""

from __future__ import annotations

import sys

from cone_env.cli import main

if __name__ == "__main__":
    sys.exit(main(["paper", *sys.argv[1:]]))
