"""Reading a run back: the MCAP log as tables, metrics, text, plots, recovery of a cut log."""
