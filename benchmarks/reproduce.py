"""The appendix's reproduction grid (``eps-reproduce``), writing to ``benchmarks/results/reproduce`` by default.

    python benchmarks/reproduce.py --help

The grid itself is ``eps_torchrl.reproduction`` (the ``eps-reproduce`` command of an installed
package); this script only gives it the repository's results folder as its default.
"""

from pathlib import Path

from eps_torchrl.reproduction.__main__ import main

if __name__ == "__main__":
    main(default_out=Path(__file__).resolve().parent / "results" / "reproduce")
