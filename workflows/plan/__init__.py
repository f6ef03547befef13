"""``gcut3r plan``: whether a recipe fits a GPU, from a measured step (:mod:`.planner`)."""
