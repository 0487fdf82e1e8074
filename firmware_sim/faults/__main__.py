"""``python -m firmware_sim.faults``: the fault campaign's CLI (:mod:`firmware_sim.fault_campaign`)."""

import sys

from firmware_sim.fault_campaign import main

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
