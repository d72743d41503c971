"""The command-line jobs, one module per ``kalicalib`` command, each with ``run(args)``.

The parser lives in :mod:`kalicalib.cli`, which imports a job only when its command runs
(training needs torch; ``kalicalib --help`` does not)."""
