"""py_trees behaviours: the action leaf, clock-driven guards, the scan fallback, replanning and retreat."""
