"""``python -m strider_jax.cli``: the ``strider`` command without the console script."""

import sys

from strider_jax.cli import main

sys.exit(main())
