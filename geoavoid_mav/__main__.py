"""``python -m geoavoid_mav`` is the ``geoavoid`` console script."""

import sys

from geoavoid_mav.cli import main

sys.exit(main())
