"""The command line (``terramesh``): a thin layer over the pipeline and the stages."""
