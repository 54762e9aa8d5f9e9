"""How `make derive` is run does not change what it writes: the documents in a second process or in
this one, the float functions renamed from the double build or built on their own."""

import filecmp

from derive.__main__ import generate, renamed
from derive.codegen.c_code import generate_c
from derive.codegen.functions import build_functions


def _tree(root):
    return sorted(p.relative_to(root).as_posix() for p in root.rglob("*") if p.is_file())


def test_documents_in_a_second_process_or_in_this_one(tmp_path):
    # tests/test_generated_drift.py checks the default (parallel) path against generated/.
    (tmp_path / "parallel").mkdir()
    (tmp_path / "serial").mkdir()
    generate(tmp_path / "parallel", log=lambda *a: None, parallel=True)
    generate(tmp_path / "serial", log=lambda *a: None, parallel=False)
    names = _tree(tmp_path / "parallel")
    assert names == _tree(tmp_path / "serial")
    assert "MODEL.md" in names and "ERRATA.md" in names
    for name in names:
        assert filecmp.cmp(tmp_path / "parallel" / name, tmp_path / "serial" / name, shallow=False), name


def test_renamed_float_functions_write_the_same_c_as_their_own_build(tmp_path):
    double = build_functions("twip_cas_")
    own = build_functions("twip_f32_cas_")
    copy = renamed(double, "twip_cas_", "twip_f32_cas_")
    assert [f.function.name() for f in copy] == [f.function.name() for f in own]
    assert [(f.doc, f.shapes) for f in copy] == [(f.doc, f.shapes) for f in own]
    generate_c(own, tmp_path / "own", "twip_f32_cas", "float", "")
    generate_c(copy, tmp_path / "copy", "twip_f32_cas", "float", "")
    for name in ("twip_f32_cas.c", "twip_f32_cas.h"):
        assert (tmp_path / "own" / name).read_text() == (tmp_path / "copy" / name).read_text()
