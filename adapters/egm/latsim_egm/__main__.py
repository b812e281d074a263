"""``python -m latsim_egm``: the ``latsim-egm`` command."""

from latsim_egm.cli import main

raise SystemExit(main())
