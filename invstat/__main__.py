"""``python -m invstat``: the same as the ``invstat`` command."""

from invstat.cli import main

raise SystemExit(main())
