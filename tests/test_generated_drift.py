"""generated/ is what `make derive` writes now, byte for byte."""

from derive.__main__ import stale_files


def test_generated_tree_is_fresh():
    stale = stale_files()
    assert not stale, "generated/ is stale; run `make derive`. Differing: " + ", ".join(stale)
