"""The package type-checks (mypy, basic mode, configured in pyproject.toml), and the shape
annotations of the public state classes are real jaxtyping annotations."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import jaxgran as jg

ROOT = Path(jg.__file__).resolve().parent.parent


@pytest.mark.skipif(shutil.which("mypy") is None and sys.modules.get("mypy") is None,
                    reason="mypy not installed (it is in the test extra)")
@pytest.mark.heavy
def test_mypy_is_clean_on_the_package(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "mypy", "--cache-dir", str(tmp_path / "cache"),
                           "--config-file", str(ROOT / "pyproject.toml")],
                          cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-2000:]


def test_state_classes_carry_shape_annotations():
    import typing

    for cls in (jg.State, jg.Kinematics, jg.Trajectory):
        hints = typing.get_type_hints(cls)
        shaped = [name for name, h in hints.items() if "jaxtyping" in type(h).__module__
                  or "jaxtyping" in getattr(h, "__module__", "")]
        assert shaped, f"{cls.__name__} has no jaxtyping field annotations"
