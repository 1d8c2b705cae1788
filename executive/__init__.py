"""The executive: tree loader, registry glue, runner, journal, tracer, reports and the CLI."""
