"""One module per ``optcal`` subcommand (see optcal.cli)."""
