"""``python -m mjquad``: the same command line as the ``mjquad`` script."""

import sys

from mjquad.cli import main

sys.exit(main())
