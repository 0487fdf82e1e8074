"""``python -m firmware_sim.faults``: the fault campaign's CLI (:mod:`firmware_sim.faults.campaign`)."""

import sys

from firmware_sim.faults.campaign import main

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
