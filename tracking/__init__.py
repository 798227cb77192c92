"""Sources, tracker, MCAP logs, benchmarks and the ``silpose`` command line."""
