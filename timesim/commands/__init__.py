"""The service layer: config -> result object (:class:`~.outcome.Outcome`) for every
command; what sweeps, experiments and the CLI call."""
