"""Exit codes of the commands (design.md "Commands"), defined once.

simulate, bringup and start_plant return all four; a node that refuses to start returns
EXIT_INVALID; report, growth_report and replay use EXIT_COMPLETED for success, EXIT_INVALID
for an input they cannot use and EXIT_FAILURE for anything else; the study returns
EXIT_INTERRUPTED on Ctrl-C (its finished samples are on disk).
"""

from __future__ import annotations

EXIT_COMPLETED = 0   # the run completed (no break); for the other commands: success
EXIT_FAILURE = 1     # any other failure: graph not connected, a node lost, interrupted, I/O
EXIT_INVALID = 2     # an invalid scenario, parameter, option or input file (message names it)
EXIT_BREAK = 3       # the run ended because the supervisor issued the break
EXIT_INTERRUPTED = 130  # the study, on Ctrl-C (128 + SIGINT, as a shell reports it)
