"""Sessions on disk: one MCAP file per run, written as the run goes (readable after a crash)
and read back as the same event stream."""
