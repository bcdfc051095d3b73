"""Each shared fact has one home that the others import (STYLE: one home for each fact):
the action set, the forest seed ranges, the angle wrap, the observation's shape, the looks'
names and the model formats are defined once in the package (None: defined nowhere, only
imported under that name)."""
import ast
import re
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[2] / "deepflight"
HOMES = {
    "N_ACTIONS": "common/actions.py", "YAW_RATE_STEP_RAD_S": "common/actions.py", "yaw_rate_of": "common/actions.py",
    "FORWARD_SPEED_M_S": "common/actions.py",
    "TRAIN_SEED_LIMIT": "common/seeds.py", "EVAL_SEED_BASE": "common/seeds.py", "VALIDATION_SEED_BASE": "common/seeds.py",
    "CALIBRATION_SEED_BASE": "common/seeds.py", "HELDOUT_SEED_BASE": "common/seeds.py",
    "wrap_pi": "common/angles.py", "wrap_angle": None,
    "FRAME_SIZE": "common/observation.py", "STACK": "common/observation.py", "SHAPE": "common/observation.py",
    "POLICY_FRAME_SIZE": None, "INPUT_SHAPE": None, "IN_CHANNELS": None,
    "OFFBOARD_API_PORT": "common/ports.py", "GROUND_STATION_PORT": "common/ports.py", "VEHICLE_PORT": "common/ports.py",
    "CAMERA_PORT": "common/ports.py", "VIEW_CAMERA_PORT": "common/ports.py", "SCAN_PORT": "common/ports.py",
    "LOOKS": "common/looks.py", "TRAINING_LOOKS": "common/looks.py", "DEFAULT_LOOKS": "common/looks.py",
    "FORMATS": "common/modelfile.py", "RUNNER_FORMATS": "common/modelfile.py", "EVAL_FORMATS": "common/modelfile.py",
    "EXPORTED": "common/modelfile.py", "FILE_NAMES": "common/modelfile.py", "RUNTIMES": "common/modelfile.py",
    "ENGINE_SUFFIXES": "common/modelfile.py", "SUFFIXES": "common/modelfile.py",
    "MODEL_SUFFIXES": None, "_FILE_NAMES": None, "_RUNTIMES": None,
    "RECORD_FILE": "common/modelfile.py", "RECORD_KEY": "common/modelfile.py", "model_record": "common/modelfile.py",
    "read_record": "common/modelfile.py", "check_record": "common/modelfile.py", "check_model": "common/modelfile.py",
}
# The model formats' names, and what exported model files' names end in (the trainer's own
# checkpoint.pt, best.pt and step_N.pt are its run folder's layout, not a format's).
FORMAT_NAMES = {"ts", "int8", "onnx", "trt", "torchscript"}
MODEL_FILE = re.compile(r"^\S*\.(ts|onnx|engine|plan)$")
NOT_MODEL_FILES = {"ai.onnx",  # ONNX's operator domain
                   "mission.plan", "FILE.plan"}  # QGroundControl's mission files, not TensorRT plans
# Command modules that still spell formats: none since the commands moved to deepflight/cli/
# and take the names from common/modelfile.py (``inference.BACKENDS``, ``config.DEFAULT_MODEL``).
# Nothing may join it.
PENDING = {}


def _module_level_definitions():
    for path in PACKAGE.rglob("*.py"):
        tree = ast.parse(path.read_text(), str(path))
        for node in tree.body:
            if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
                yield path, node.name
            elif isinstance(node, (ast.Assign, ast.AnnAssign)):
                targets = node.targets if isinstance(node, ast.Assign) else [node.target]
                for t in targets:
                    for n in ast.walk(t):
                        if isinstance(n, ast.Name):
                            yield path, n.id


def test_each_shared_fact_is_defined_once_in_its_home():
    found = {}
    for path, name in _module_level_definitions():
        if name in HOMES:
            found.setdefault(name, []).append(path.relative_to(PACKAGE).as_posix())
    for name, home in HOMES.items():
        assert found.get(name, []) == ([home] if home else []), (name, found.get(name))


def test_no_module_spells_a_port_of_spec_4_as_a_number():
    """The ports live in common/ports.py; code elsewhere names them (comments and docs may say them)."""
    ports = {14540, 14550, 14580, 5600, 5601, 5602}
    found = []
    for path in PACKAGE.rglob("*.py"):
        if path.relative_to(PACKAGE).as_posix() == "common/ports.py":
            continue
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Constant) and type(node.value) is int and node.value in ports:
                found.append(f"{path.relative_to(PACKAGE)}:{node.lineno} {node.value}")
    assert not found, found


def _docstrings(tree):
    bodies = [n.body for n in ast.walk(tree) if isinstance(n, (ast.Module, ast.ClassDef, ast.FunctionDef))]
    return {id(b[0].value) for b in bodies if b and isinstance(b[0], ast.Expr) and isinstance(b[0].value, ast.Constant)}


def test_no_module_spells_a_model_format_or_an_exported_file_name():
    """The formats' names (ts, int8, onnx, trt, torchscript), the exported files' names and
    their suffixes live in common/modelfile.py; code elsewhere names them (docstrings, comments
    and sentences in messages may say them)."""
    found, pending = [], {}
    for path in PACKAGE.rglob("*.py"):
        rel = path.relative_to(PACKAGE).as_posix()
        if rel == "common/modelfile.py":
            continue
        tree = ast.parse(path.read_text(), str(path))
        docs = _docstrings(tree)
        for node in ast.walk(tree):
            if isinstance(node, ast.Constant) and type(node.value) is str and id(node) not in docs:
                text = node.value
                if text in FORMAT_NAMES or (MODEL_FILE.match(text) and text not in NOT_MODEL_FILES):
                    if text in PENDING.get(path.stem, ()):
                        pending.setdefault(path.stem, set()).add(text)
                    else:
                        found.append(f"{rel}:{node.lineno} {text!r}")
    assert not found, found
    assert pending == PENDING, ("PENDING lists what a command module no longer spells: drop it", pending)


def test_the_model_formats_home_names_what_export_writes_and_the_runner_flies():
    from deepflight.common import modelfile
    from deepflight.onboard import config, inference
    from deepflight.policy import export

    assert export.FILES[:3] == tuple(modelfile.FILE_NAMES[f] for f in modelfile.EXPORTED) == (
        "dqn.ts", "dqn_int8.ts", "dqn.onnx")
    assert inference.BACKENDS == ("auto",) + modelfile.RUNNER_FORMATS and config.DEFAULT_MODEL == "models/dqn.ts"
    assert set(modelfile.RUNTIMES) == set(modelfile.RUNNER_FORMATS)
    assert all(modelfile.FILE_NAMES[f].endswith(modelfile.SUFFIXES) for f in modelfile.EXPORTED)


def test_the_homes_give_the_papers_values():
    from deepflight.common import actions, observation, seeds
    from deepflight.common.angles import wrap_pi

    assert actions.N_ACTIONS == 9 and [actions.yaw_rate_of(a) for a in (0, 4, 8)] == pytest.approx([-0.8, 0, 0.8])
    assert actions.FORWARD_SPEED_M_S == 1.0  # SPEC §1
    assert seeds.TRAIN_SEED_LIMIT <= seeds.EVAL_SEED_BASE < seeds.VALIDATION_SEED_BASE < seeds.CALIBRATION_SEED_BASE
    assert observation.SHAPE == (4, 84, 84)  # SPEC §1
    assert wrap_pi(3.5) == pytest.approx(3.5 - 2 * 3.141592653589793) and wrap_pi(-3.141592653589793) < 0
