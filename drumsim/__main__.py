"""``python -m drumsim``: the command line (drumsim.cli)."""

from drumsim.cli import main

main(prog_name="drumsim")
