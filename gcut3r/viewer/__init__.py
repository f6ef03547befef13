"""``gcut3r view``: an interactive 3-D view of a reconstruction folder (viser, optional extra
``gcut3r[viewer]``).

Layers, from data to pixels: :mod:`~gcut3r.viewer.nodes` (what is drawn, backend-free),
:mod:`~gcut3r.viewer.layers` (a folder + the controls' settings -> nodes, through the export
filters of :mod:`gcut3r.inference.filters`), :mod:`~gcut3r.viewer.live` (nodes per frame while
``gcut3r reconstruct --view`` streams), :mod:`~gcut3r.viewer.viser_backend` (nodes -> a viser
scene) and :mod:`~gcut3r.viewer.app` (the controls, the server, the static HTML export);
:mod:`~gcut3r.viewer.access` decides who may talk to the server (its own page, with the run's token).
"""
