"""``python -m firmware_sim.campaign``: the same as ``mpcgen campaign``."""

import argparse
import sys

from firmware_sim.campaign import add_arguments, main

if __name__ == "__main__":
    p = argparse.ArgumentParser(prog="python -m firmware_sim.campaign")
    add_arguments(p)
    sys.exit(main(p.parse_args()))
