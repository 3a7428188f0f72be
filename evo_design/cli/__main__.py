"""``python -m evo_design.cli``: the ``evo-design`` command."""
import sys

from evo_design.cli import main

sys.exit(main())
