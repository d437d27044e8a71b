"""The operator station: a web page to plan, review, run, watch and replay (``arrc serve``)."""
