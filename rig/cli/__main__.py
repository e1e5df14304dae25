"""``python -m rig.cli …``: the ``rig`` command."""

import sys

from rig.cli.entry import main

sys.exit(main())
