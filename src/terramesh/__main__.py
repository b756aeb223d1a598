"""``python -m terramesh``: the command line, as the ``terramesh`` script."""

from terramesh.cli.main import entry

entry()
