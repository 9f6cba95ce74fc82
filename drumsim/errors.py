"""Exceptions that the CLI maps to exit codes, and the exit codes themselves: their one home (docs/CLI.md, "Exit codes")."""


class InputError(Exception):
    """Bad input: a config key or value, an option, a file that is not ours. Exit code 2.

    The message is one line: which key or file, which value, what is allowed.
    """


class RunFailed(Exception):
    """The run went bad (NaN, a grain leaving the drum, overlaps blowing up). Exit code 1.

    Raised after a checkpoint has been written.
    """


class BlowUp(RunFailed):
    """``Simulation.run()`` found the state unphysical (NaN, a grain outside the drum or far too
    fast, overlaps blown up). The Simulation keeps the failing state for inspection."""


class Interrupted(Exception):
    """SIGINT/SIGTERM arrived; a checkpoint was written. Exit code 75."""


EXIT_OK = 0
EXIT_FAILED = 1
EXIT_INPUT = 2
EXIT_INTERRUPTED = 75

# what each exit code means, for messages and summaries (the sweep's status column)
EXIT_NAMES = {EXIT_OK: "done", EXIT_FAILED: "run failed", EXIT_INPUT: "bad input", EXIT_INTERRUPTED: "interrupted"}
