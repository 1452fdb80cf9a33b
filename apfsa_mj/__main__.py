"""``python -m apfsa_mj`` runs the command line."""

import sys

from apfsa_mj.cli import main

sys.exit(main())
