"""``python -m robot.emulator --host 127.0.0.2``: run the UR controller emulator (see ``server``)."""

import sys

from robot.emulator.server import main

sys.exit(main())
