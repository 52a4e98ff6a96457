"""``python -m torchrl_crowd COMMAND ...`` is ``torchrl-crowd COMMAND ...``."""
import sys

from torchrl_crowd.cli import main

sys.exit(main())
