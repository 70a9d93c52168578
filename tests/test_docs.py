"""README and docs name what the package has: every scene factory, CLI command and module
(a doc that drifts from the code fails here, not in a newcomer's first hour)."""

from __future__ import annotations

import inspect
from pathlib import Path

import jaxgran as jg
from jaxgran import cli

ROOT = Path(jg.__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text()
API = (ROOT / "docs" / "api.md").read_text()
GUIDE = (ROOT / "docs" / "guide.md").read_text()


def _factories():
    return [name for name, f in inspect.getmembers(jg.scenes, inspect.isfunction)
            if f.__module__ == jg.scenes.__name__ and not name.startswith("_")
            and inspect.signature(f).return_annotation in ("Scene", jg.scenes.Scene)]


def test_every_scene_factory_is_in_the_readme_table_and_the_api():
    factories = _factories()
    assert "drum" in factories and "silo" in factories
    for name in factories:
        assert f"| `{name}(" in README, f"README scenes table lacks {name}"
        assert f"jg.scenes.{name}(" in API, f"docs/api.md lacks jg.scenes.{name}"


def test_every_cli_command_is_documented():
    for command in cli.COMMANDS:
        assert f"jaxgran {command}" in README, f"README lacks `jaxgran {command}`"
        assert f"jaxgran {command}" in GUIDE, f"docs/guide.md lacks `jaxgran {command}`"


def test_every_module_is_in_the_readme_layout():
    layout = README[README.index("## Layout"):]
    for path in sorted((ROOT / "jaxgran").rglob("*.py")):
        if path.name == "__init__.py" or path.parent.name == "scene_files":
            continue
        name = path.stem
        assert f"`{name}`" in layout, f"README layout lacks the module {path.relative_to(ROOT)}"
    for layer in ("core", "geometry", "analysis", "transport", "mechanics", "setup", "io", "run", "fit"):
        assert f"| `{layer}` |" in layout, f"README layout lacks the layer {layer}"


def test_ci_runs_the_readme_test_command():
    """The README's test command is CI's first stage, word for word."""
    ci = (ROOT / ".ci" / "run").read_text()
    block = README[README.index("## Install and the two commands"):]
    line = next(s for s in block.splitlines() if s.startswith("python -m pytest"))
    command = line.split("#")[0].strip()
    assert f"stage {command}\n" in ci, f"README test command {command!r} is not what .ci/run runs"
