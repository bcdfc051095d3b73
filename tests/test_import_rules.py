"""The import rules of docs/ARCHITECTURE.md, enforced: a layer imports only the layers its row
names, wherever the import stands (top of the module or inside a function).

The commands (``deepflight/cli/``) sit on top of every layer and no layer imports them. The
commands that ship to the aircraft (``deepflight/cli/onboard/`` and the dispatcher
``deepflight/cli/__init__.py``) import only what ships with them.
"""
import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "deepflight"

# layer -> the deepflight layers its modules may import (docs/ARCHITECTURE.md, "may import")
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
    "cli": {"common", "link", "sim", "autopilot_bridge", "onboard", "policy", "ground", "harness", "scale"},
}
# What ships to the aircraft (deployment/jetson/deploy.sh's PACKAGES, with their parents' __init__.py).
SHIPPED = ("common", "link", "onboard", "cli/onboard")
SHIPPED_MAY_IMPORT = {"common", "link", "onboard", "cli"}
NEVER_ON_THE_AIRCRAFT = ("deepflight.sim", "deepflight.policy", "deepflight.autopilot_bridge", "deepflight.harness",
                         "deepflight.ground", "deepflight.scale", "pybullet", "gymnasium", "mavsdk", "ray")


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
            continue  # deepflight/__init__.py: the package's version, nothing more
        layer = rel.parts[0]
        for module in _imports(path):
            parts = module.split(".")
            if parts[0] == "deepflight" and len(parts) > 1 and parts[1] != layer:
                yield rel.as_posix(), layer, parts[1]


def test_every_layer_imports_only_what_its_row_allows():
    wrong = [f"{rel} imports deepflight.{target}" for rel, layer, target in _layer_imports()
             if target not in MAY_IMPORT[layer]]
    assert not wrong, wrong


def test_no_layer_imports_a_command():
    """Library code lives in the layers (``autopilot_bridge/scene.py``'s ``load_scene``,
    ``policy/train.py``'s ``parse_overrides``, ``onboard/checks.py``), never in a command."""
    wrong = [f"{rel} imports deepflight.cli" for rel, layer, target in _layer_imports()
             if target == "cli" and layer != "cli"]
    assert not wrong, wrong
    assert not list(PACKAGE.rglob("*_cli.py")), "a command module inside a layer"


def _shipped_files():
    for folder in SHIPPED:
        yield from sorted((PACKAGE / folder).glob("*.py"))
    yield PACKAGE / "__init__.py"
    yield PACKAGE / "cli" / "__init__.py"
    yield PACKAGE / "cli" / "__main__.py"


def test_what_ships_to_the_aircraft_imports_only_what_ships_with_it():
    """Not even inside a function: the Jetson has no simulator, trainer, MAVSDK or Ray."""
    wrong = []
    for path in _shipped_files():
        rel = path.relative_to(PACKAGE).as_posix()
        for module in _imports(path):
            parts = module.split(".")
            if module.startswith(NEVER_ON_THE_AIRCRAFT):
                wrong.append(f"{rel} imports {module}")
            elif parts[0] == "deepflight" and len(parts) > 1 and parts[1] not in SHIPPED_MAY_IMPORT:
                wrong.append(f"{rel} imports {module}")
            elif module.startswith("deepflight.cli.") and not module.startswith("deepflight.cli.onboard"):
                wrong.append(f"{rel} imports {module} (a command that does not ship)")
    assert not wrong, wrong


def test_the_link_never_imports_torch():
    for path in sorted((PACKAGE / "link").glob("*.py")):
        assert not [m for m in _imports(path) if m.split(".")[0] == "torch"], path.name


def test_the_rules_cover_every_layer():
    layers = {p.name for p in PACKAGE.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    assert layers == set(MAY_IMPORT)
