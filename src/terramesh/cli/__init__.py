"""Command-line interface: a thin layer over :mod:`terramesh.pipeline` and the stages."""
