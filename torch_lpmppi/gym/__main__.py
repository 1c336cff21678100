"""``python -m torch_lpmppi.gym``: see :mod:`torch_lpmppi.gym.cli`."""

import sys

from .cli import main

sys.exit(main())
