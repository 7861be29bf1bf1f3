"""``python -m cauto_opt`` runs the command-line interface."""

from cauto_opt.cli.main import main

raise SystemExit(main())
