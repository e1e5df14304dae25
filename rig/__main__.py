"""``python -m rig …``: the ``rig`` command, as installed (``rig.cli:main``)."""

import sys

from rig.cli.entry import main

sys.exit(main())
