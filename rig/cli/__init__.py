"""The ``rig`` command line: one module per command, the options they share
(:mod:`rig.cli.options`) and the error-to-exit-code :func:`main` (:mod:`rig.cli.entry`:
not named ``main``, which the function exported here would shadow).

Only this package sees ``argparse``: each command reads its options and calls library
functions with plain typed parameters.
"""

from rig.cli.entry import main

__all__ = ["main"]
