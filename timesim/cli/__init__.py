"""Command line: argument parsing and the printing of tables and JSON."""
from timesim.cli.main import main

__all__ = ["main"]
