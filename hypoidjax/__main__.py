"""``python -m hypoidjax``: the same as the ``hypoidjax`` command."""

import sys

from .cli import main


sys.exit(main())
