"""``python -m sitl ...`` is ``geoavoid sitl ...``."""

from __future__ import annotations

import sys

from geoavoid_mav.cli import main

if __name__ == "__main__":
    sys.exit(main(["sitl", *sys.argv[1:]]))
