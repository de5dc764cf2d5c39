"""``python -m optcal`` runs the command line."""

from optcal.cli import main

raise SystemExit(main())
