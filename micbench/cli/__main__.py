"""``python -m micbench.cli``: the command line."""

from micbench.cli import main

main()
