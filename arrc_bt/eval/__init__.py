"""The evaluation protocol: task sets, conditions, metrics and reports (``arrc eval``)."""
