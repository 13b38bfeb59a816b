"""The dd-sph command with the Yukawa model of yukawa.py registered."""
import sys

import yukawa  # noqa: F401  (registers the model)
from dd_sph.cli import main

sys.exit(main())
