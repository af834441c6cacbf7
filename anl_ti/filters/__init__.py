"""Bayes filters on the belief grid, behind `anl_ti.pipeline.Filter` (and fused updaters behind `BeliefUpdater`)."""
