"""The recipe files of gcut3r (YAML, read by ``gcut3r fit --config``), shipped with the package as
data; :func:`gcut3r.recipes.resolve_recipe` finds them from any folder. Nothing to import."""
