"""``gcut3r ablate``: a grid of training runs (axes of recipe overlays x seeds) -> a table with
confidence intervals (``docs/ablations.md``).

Modules, one concept each: :mod:`~workflows.ablate.spec` (what to run), :mod:`~workflows.ablate.plan`
(the cells), :mod:`~workflows.ablate.compose` (each cell's outputs in its folder),
:mod:`~workflows.ablate.cells` (fit, resume, measure one cell), :mod:`~workflows.ablate.measures`
(the measure registry), :mod:`~workflows.ablate.launch` (local / SLURM), :mod:`~workflows.ablate.state`
(the output folder's record), :mod:`~workflows.ablate.stats` (intervals, paired differences),
:mod:`~workflows.ablate.report` and :mod:`~workflows.ablate.plots` (tables and figures),
:mod:`~workflows.ablate.runner` (the whole run) and :mod:`~workflows.ablate.cli` (the verb).
"""
