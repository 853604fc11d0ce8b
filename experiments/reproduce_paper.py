"""Regenerate every figure panel of Calvitti & Beer (2000) into a folder of PNGs.

    python experiments/reproduce_paper.py [--quick] [-o DIR]

Same as ``legjax reproduce``; see ``legjax/reproduce.py`` and ``docs/reproduction.md``.
"""

import sys

from legjax.cli import main

if __name__ == "__main__":
    sys.exit(main(["reproduce", *sys.argv[1:]]))
