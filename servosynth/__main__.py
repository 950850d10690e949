"""``python -m servosynth`` runs the command line."""

import sys

from servosynth.cli import main

sys.exit(main())
