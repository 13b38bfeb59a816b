"""The README cannot drift: its configuration reference is the generated one."""
from pathlib import Path

from dd_sph import config

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_configuration_reference_matches_the_code():
    text = README.read_text()
    start, end = "<!-- config-reference:start -->\n", "<!-- config-reference:end -->"
    documented = text[text.index(start) + len(start):text.index(end)].strip()
    assert documented == config.reference().strip(), (
        "README's configuration reference is stale: regenerate it from config.reference()")
