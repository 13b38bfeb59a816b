"""Regenerate the configuration reference in README.md from dd_sph/config.py."""
from pathlib import Path

from dd_sph import config

path = Path(__file__).resolve().parents[1] / "README.md"
text = path.read_text()
start, end = "<!-- config-reference:start -->\n", "<!-- config-reference:end -->"
i, j = text.index(start) + len(start), text.index(end)
path.write_text(text[:i] + config.reference() + "\n" + text[j:])
