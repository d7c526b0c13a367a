"""Sub-commands of the ``qpik`` CLI (see qpik/cli.py)."""
