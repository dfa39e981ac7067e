#!/usr/bin/env python3
"""Solver benchmarks; the same as ``warp-pcisph bench`` (see warp_pcisph/bench.py).

    python tools/bench.py                 # every case, table on stdout, bench.json
    python tools/bench.py dam_break --threads 2
    python tools/bench.py --quick         # tiny sizes: checks that it runs
"""

import sys

from warp_pcisph.bench import main

if __name__ == "__main__":
    sys.exit(main())
