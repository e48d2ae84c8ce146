"""``python -m hypoidjax.cli``: the same as the ``hypoidjax`` command."""

import sys

from . import main


sys.exit(main())
