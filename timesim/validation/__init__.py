"""The checks of ``timesim validate``, one module each (common: shared pieces).

The driver, the CLI and the description of every check are in :mod:`timesim.validation.suite`."""
