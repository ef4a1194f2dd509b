"""The ``qpbench`` command line: argparse, dispatch and progress; the only layer that prints."""
