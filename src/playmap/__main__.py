"""``python -m playmap`` runs the command line."""

from playmap.cli import run

run()
