"""``python -m manigraph``: the same command line as ``manigraph``."""

from manigraph.cli import main

raise SystemExit(main())
