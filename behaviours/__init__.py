"""py_trees behaviours: the action leaf, clock-driven guards, the variants fallback, replanning and retreat."""
