"""python/lbmpc/_core.pyi declares every public class, method and property of the compiled module."""

import ast
import inspect
from pathlib import Path

import lbmpc._core as core

STUB = Path(__file__).resolve().parents[2] / "python" / "lbmpc" / "_core.pyi"


def stub_classes():
    tree = ast.parse(STUB.read_text())
    return {
        node.name: {item.name for item in node.body if isinstance(item, ast.FunctionDef)}
        for node in tree.body
        if isinstance(node, ast.ClassDef)
    }


def test_stub_lists_every_class_and_member_of_the_module():
    declared = stub_classes()
    for name, cls in inspect.getmembers(core, inspect.isclass):
        assert name in declared, f"class {name} missing from _core.pyi"
        public = {m for m in vars(cls) if not m.startswith("_")}
        missing = public - declared[name]
        assert not missing, f"{name}: {sorted(missing)} missing from _core.pyi (run scripts/make_stub.py)"
    assert set(declared) <= {name for name, _ in inspect.getmembers(core, inspect.isclass)}
