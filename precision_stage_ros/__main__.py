"""``python -m precision_stage_ros``: the precision-stage command."""

import sys

from .app.cli import main

sys.exit(main())
