"""``python -m vlmplan ...`` is the ``vlmplan`` command."""

import sys

from .cli import main

sys.exit(main())
