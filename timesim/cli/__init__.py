"""Command line: argument parsing and the printing of tables and JSON.

:func:`main` is the program's entry point: until the command's own handlers are in place
(while numpy and the rest load), SIGINT and SIGTERM end the process quietly with status
128 + signal number, before any work has started."""
import os
import signal


def _quiet_exit(signum, frame):
    os._exit(128 + signum)


def main(argv=None) -> int:
    """``timesim ...``: the exit status of :func:`timesim.cli.main.main`."""
    for s in (signal.SIGINT, signal.SIGTERM):
        if signal.getsignal(s) is not signal.SIG_IGN:    # e.g. nohup, background jobs
            signal.signal(s, _quiet_exit)
    from timesim.cli.main import main as run_command

    return run_command(argv)


__all__ = ["main"]
