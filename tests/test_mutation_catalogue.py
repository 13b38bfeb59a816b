"""The deliberate bugs of ``tests/mutations/catalogue.py`` still fit the code: each edit's
text occurs exactly once in its file, as ``tests/mutations/run.py`` needs to apply it,
and the tests named to catch it exist."""
import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("catalogue", ROOT / "tests/mutations/catalogue.py")
catalogue = importlib.util.module_from_spec(spec)
spec.loader.exec_module(catalogue)


@pytest.mark.parametrize("mutation", catalogue.MUTATIONS, ids=lambda m: m["name"])
def test_every_edit_applies_once_and_its_tests_exist(mutation):
    for path, old, new in mutation["edits"]:
        assert old != new
        assert (ROOT / path).read_text().count(old) == 1, (path, old)
    files = [t.split("::")[0] for t in mutation["tests"] if t.startswith("tests/")]
    assert files and all((ROOT / f).is_file() for f in files), mutation["tests"]


def test_the_names_are_unique():
    names = [m["name"] for m in catalogue.MUTATIONS]
    assert len(set(names)) == len(names)
