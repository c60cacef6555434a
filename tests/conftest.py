import ast
import json
from pathlib import Path

import numpy as np
import pytest

from symdfl.data.load import load_case


@pytest.fixture(scope="session")
def case():
    return load_case("wang1997")


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def tampered(work, proof: dict, name: str, edit, check, error) -> str:
    """The message with which ``check`` rejects ``proof`` after ``edit`` (written to
    ``work/name.json``): the proof-file mutation tests of both certified-CCT checkers."""
    p = json.loads(json.dumps(proof))
    edit(p)
    path = work / f"{name}.json"
    path.write_text(json.dumps(p))
    with pytest.raises(error) as exc:
        check(path)
    return str(exc.value)


def certification_imports(*names: str) -> set:
    """Every module the named files of symdfl/certification import (relative ones with their
    dots): what the checkers' independence tests compare with what they allow."""
    import symdfl
    mods = set()
    for name in names:
        src = (Path(symdfl.__file__).parent / "certification" / name).read_text()
        for node in ast.walk(ast.parse(src)):
            if isinstance(node, ast.Import):
                mods |= {a.name for a in node.names}
            elif isinstance(node, ast.ImportFrom):
                mods.add(("." * node.level) + (node.module or ""))
    return mods
