"""``python -m dmocc`` is the ``dmocc`` command."""

import sys

from dmocc.cli import main

sys.exit(main())
