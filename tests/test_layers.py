"""The layers ARCHITECTURE.md states hold: `lint-imports` checks pyproject.toml's contracts over every
import (function-level ones too), so an arrow that breaks them fails the suite."""

import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def lint_imports(*args: str) -> subprocess.CompletedProcess:
    exe = shutil.which("lint-imports", path=str(Path(sys.executable).parent)) or "lint-imports"
    return subprocess.run([exe, *args], cwd=REPO, capture_output=True, text=True, timeout=300)


def test_the_layers_hold():
    done = lint_imports()
    assert done.returncode == 0, done.stdout + done.stderr
    assert "3 kept, 0 broken" in done.stdout


def test_a_broken_layer_is_reported(tmp_path):
    """The same checker with the layers upside down (prior_common above the services): it must fail."""
    config = tmp_path / "upside_down.toml"
    config.write_text('[tool.importlinter]\nroot_packages = ["prior_cli", "services", "prior_common"]\n\n'
                      '[[tool.importlinter.contracts]]\nname = "upside down"\ntype = "layers"\n'
                      'layers = ["prior_common", "services", "prior_cli"]\n')
    done = lint_imports("--config", str(config))
    assert done.returncode != 0 and "BROKEN" in done.stdout.upper()
