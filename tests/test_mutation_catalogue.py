"""The deliberate bugs of ``tests/mutations/catalogue.py`` still fit the code: each edit
applies as ``tests/mutations/run.py`` applies it (its text occurs exactly once in its
file), and the tests named to catch it exist."""
import importlib.util
import shutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("mutations_run", ROOT / "tests/mutations/run.py")
run = importlib.util.module_from_spec(spec)
spec.loader.exec_module(run)


@pytest.mark.parametrize("mutation", run.MUTATIONS, ids=lambda m: m["name"])
def test_every_edit_applies_once_and_its_tests_exist(mutation, tmp_path):
    for path, old, new in mutation["edits"]:
        assert old != new
        (tmp_path / path).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / path, tmp_path / path)
    run.apply(tmp_path, mutation["edits"])  # (SystemExit where an edit does not occur once)
    files = [t.split("::")[0] for t in mutation["tests"] if t.startswith("tests/")]
    assert files and all((ROOT / f).is_file() for f in files), mutation["tests"]


def test_the_names_are_unique():
    names = [m["name"] for m in run.MUTATIONS]
    assert len(set(names)) == len(names)
