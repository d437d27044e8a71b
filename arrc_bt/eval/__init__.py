"""The evaluation protocol: scan / approach / pick-place tasks, metrics, ablations and reports."""
