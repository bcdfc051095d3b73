"""The import rules of docs/ARCHITECTURE.md, enforced: a layer imports only the layers its row
names, wherever the import stands (top of the module or inside a function).

Command modules (``*_cli.py``, ``cli.py``) sit on top of the layers and may also import the
command line's shared options (``deepflight.cli``) and the optional ``scale`` layer (``--ray``);
no library module may. The command modules still live inside their layers (issue 27 moves
them apart); this test keeps new upward arrows out meanwhile.
"""
import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "deepflight"

# layer -> the deepflight layers its library modules may import (docs/ARCHITECTURE.md, "may import")
MAY_IMPORT = {
    "common": set(),
    "link": {"common"},
    "sim": {"common"},
    "autopilot_bridge": {"sim", "common", "link"},
    "onboard": {"common", "link"},
    "policy": {"sim", "common"},
    "ground": {"sim", "common", "link", "autopilot_bridge", "onboard"},
    "harness": {"sim", "common", "link", "autopilot_bridge", "onboard", "policy", "ground"},
    "scale": {"policy", "harness", "onboard", "sim", "common"},
}
COMMANDS_MAY_ALSO = {"cli", "scale"}
# the companion side of the link, which ships to the Jetson: never the simulator (its own rule)
COMPANION = tuple(sorted(p.relative_to(PACKAGE).as_posix() for p in (PACKAGE / "link").glob("*.py")))


def _imports(path: Path):
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.module


def _layer_imports():
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE)
        if len(rel.parts) == 1:
            continue  # deepflight/cli.py and __init__.py: the command line itself, above every layer
        layer = rel.parts[0]
        for module in _imports(path):
            parts = module.split(".")
            if parts[0] == "deepflight" and len(parts) > 1 and parts[1] != layer:
                yield rel.as_posix(), layer, parts[1]


def test_every_layer_imports_only_what_its_row_allows():
    wrong = []
    for rel, layer, target in _layer_imports():
        allowed = MAY_IMPORT[layer] | (COMMANDS_MAY_ALSO if rel.endswith("_cli.py") else set())
        if target not in allowed:
            wrong.append(f"{rel} imports deepflight.{target}")
    assert not wrong, wrong


def test_no_library_module_imports_a_command_module():
    """Library code lives in the layers (``autopilot_bridge/scene.py``'s ``load_scene``,
    ``policy/train.py``'s ``parse_overrides``), never in a command that others import."""
    wrong = []
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE).as_posix()
        if rel.endswith("_cli.py") or rel == "cli.py":
            continue
        wrong += [f"{rel} imports {m}" for m in _imports(path) if m.startswith("deepflight.") and m.endswith("_cli")]
    assert not wrong, wrong


def test_the_companion_side_never_imports_the_simulator_or_the_trainer():
    for rel in COMPANION:
        for module in _imports(PACKAGE / rel):
            assert not module.startswith(("deepflight.sim", "deepflight.policy", "pybullet", "gymnasium", "torch")), (
                rel, module)


def test_the_rules_cover_every_layer():
    layers = {p.name for p in PACKAGE.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    assert layers == set(MAY_IMPORT)
