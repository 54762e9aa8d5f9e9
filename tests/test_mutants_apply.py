"""Every mutant of ``make mutation`` (tests/mutation/mutants.toml) still applies to the committed
tree: its file exists and its original text is found as ``run.py`` requires (once, or after its
anchor), so a change elsewhere cannot silently turn a mutant into an error of the mutation run."""

from __future__ import annotations

import importlib.util
import shutil
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
_spec = importlib.util.spec_from_file_location("mutation_run", ROOT / "tests" / "mutation" / "run.py")
run = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(run)
MUTANTS = run.load_mutants()


def test_the_names_are_unique():
    names = [m["name"] for m in MUTANTS]
    assert len(names) == len(set(names)), sorted(n for n in names if names.count(n) > 1)


@pytest.mark.parametrize("mutant", MUTANTS, ids=[m["name"] for m in MUTANTS])
def test_each_mutant_applies_and_changes_its_file(mutant, tmp_path):
    rel = Path(mutant["file"])
    (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
    shutil.copy(ROOT / rel, tmp_path / rel)
    if rel.parts[0] == "generated":
        (tmp_path / "generated").mkdir(exist_ok=True)
        shutil.copy(ROOT / "generated" / "manifest.json", tmp_path / "generated" / "manifest.json")
    before = (tmp_path / rel).read_text()
    assert run.apply(tmp_path, mutant) is None
    assert (tmp_path / rel).read_text() != before
