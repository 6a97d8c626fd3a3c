"""The host package's structure: the link knows nothing of the simulator, and the Robot's modules
talk to each other only through public names (no ``other._private``)."""

from __future__ import annotations

import ast

from _support import ROOT

PKG = ROOT / "host" / "htetro"
ROBOT_MODULES = ["linkcore", "_link", "_session", "_waiter", "_params", "_reports", "_checks", "_robot",
                 "_cli_args"]
# Robot.connect (a classmethod) finishing the object it made is the class using its own privates.
OWN = {"_robot": {"self", "cls", "robot"}}


def _tree(module: str) -> ast.Module:
    return ast.parse((PKG / f"{module}.py").read_text(encoding="utf-8"))


def test_the_link_does_not_import_the_simulator() -> None:
    imported: list[str] = []
    for node in ast.walk(_tree("_link")):
        if isinstance(node, ast.ImportFrom):
            imported.append("." * node.level + (node.module or ""))
        elif isinstance(node, ast.Import):
            imported += [a.name for a in node.names]
    assert imported  # the walk saw the imports
    assert not [m for m in imported if "sim" in m.split(".")], imported


def _imports(path: object) -> list[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))  # type: ignore[attr-defined]
    found: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            found.append("." * node.level + (node.module or ""))
        elif isinstance(node, ast.Import):
            found += [a.name for a in node.names]
    return found


def test_the_simulator_drives_the_link_core_and_imports_neither_the_threaded_link_nor_the_views() -> None:
    # Issue 21: the twin's host re-implemented the link (and imported _link's parts), and the demo
    # imported the views. It now uses the same core as Robot; recording is handed in by the CLI.
    offenders = []
    for path in sorted((PKG / "sim").glob("*.py")):
        for module in _imports(path):
            name = module.lstrip(".")
            parts = name.split(".")
            if parts[0] in ("_link", "_robot", "_session", "_waiter", "viz") or "viz" in parts:
                offenders.append(f"{path.name}: {module}")
            if module.startswith("htetro."):
                offenders.append(f"{path.name}: {module} (absolute)")
    assert offenders == []
    assert "..linkcore" in _imports(PKG / "sim" / "host.py")


def test_no_module_of_the_robot_reaches_into_another_objects_privates() -> None:
    offenders = []
    for module in ROBOT_MODULES:
        for node in ast.walk(_tree(module)):
            own = OWN.get(module, {"self", "cls"})
            private = node.attr.startswith("_") and not node.attr.startswith("__") if isinstance(
                node, ast.Attribute) else False
            if private and not (isinstance(node.value, ast.Name) and node.value.id in own):
                offenders.append(f"{module}.py:{node.lineno}: .{node.attr}")
    assert offenders == []
