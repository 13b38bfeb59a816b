"""The dd-sph command with the Yukawa model of yukawa.py registered."""
import importlib
import sys

from dd_sph.cli import main

importlib.import_module("yukawa")  # importing it registers the model
sys.exit(main())
