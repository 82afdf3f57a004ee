"""``python -m cone_env.cli``: the ``cone-eval`` console script."""

import sys

from cone_env.cli import main

sys.exit(main())
