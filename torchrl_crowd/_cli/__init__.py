"""Thin command-line modules, one per ``torchrl-crowd`` command: each parses and validates its
arguments, then calls the library (which holds no ``argparse``). ``torchrl_crowd.cli`` dispatches."""
