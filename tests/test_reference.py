"""derive/ keeps its own copy of the reference robot (it reads nothing of the runtime): the copy
must be the runtime's preset."""

from __future__ import annotations

import tomllib
from importlib import resources

from derive.reference import NXTWAY_GS
from derive.symbols import PARAMETERS


def test_derive_reference_robot_is_the_runtime_preset():
    preset = tomllib.loads(resources.files("twip_codegen").joinpath("model/robots/nxtway-gs.toml").read_text())
    for p in PARAMETERS:
        assert NXTWAY_GS[p.key] == float(preset.get(p.key, p.default)), p.key
    assert set(NXTWAY_GS) == {p.key for p in PARAMETERS}


def test_derive_does_not_hash_or_read_runtime_files():
    from pathlib import Path

    import derive.__main__ as main
    for path in Path(main.HERE).rglob("*.py"):
        code = path.read_text()
        for reach in ("import twip_codegen", "from twip_codegen", '"twip_codegen"', "robots/", "nxtway-gs.toml"):
            assert reach not in code, (path.name, reach)
