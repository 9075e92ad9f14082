"""training/stage.sh and the stage scripts that call it, in dry run only (PRIOR_STAGE_DRY_RUN=1): nothing trains,
nothing is copied or created. Each test runs bash in a subprocess; the whole file takes about a second."""

from __future__ import annotations

import os
import shlex
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
STAGE = REPO / "training" / "stage.sh"
SCRIPTS = sorted((REPO / "training").glob("*/*/stage-*.sh"))
EXEC = 'exec "$(dirname "$0")/../../stage.sh"'
# B3 and B4 were started with --init (weights only, iteration 0) and their scripts never resume
STARTED_WITH_INIT = {"stage-b3.sh", "stage-b4.sh"}


def _env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("PRIOR_STAGE_")}
    env["PRIOR_STAGE_DRY_RUN"] = "1"
    env.update(extra)
    return env


def _bash(*args: str | Path, cwd: Path = Path("/"), **env: str) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", *map(str, args)], cwd=cwd, env=_env(**env), capture_output=True, text=True,
                          timeout=30)


def _train_words(stdout: str, run: str) -> list[str]:
    """The dry run's train command, its words after `.venv/bin/python -m prior_cli train`, log redirection checked."""
    lines = [x for x in stdout.splitlines() if x.startswith(".venv/bin/python -m prior_cli train ")]
    assert len(lines) == 1, stdout
    words = shlex.split(lines[0])
    assert words[-3:] == [">>", f"runs/{run}.log", "2>&1"], lines[0]
    return words[4:-3]


def _is_stage_call(script: Path) -> bool:
    code = [x for x in script.read_text().splitlines() if x.strip() and not x.lstrip().startswith("#")]
    return bool(code) and code[0].startswith(EXEC) and all(x.endswith("\\") for x in code[:-1])


def test_the_stage_scripts_are_found():
    assert len(SCRIPTS) >= 27 and STAGE.is_file()


@pytest.mark.parametrize("script", SCRIPTS, ids=[str(p.relative_to(REPO / "training")) for p in SCRIPTS])
def test_stage_script_dry_run_prints_its_train_command(script: Path, tmp_path: Path):
    # never run a script that does not go through stage.sh: it would ignore PRIOR_STAGE_DRY_RUN and train
    assert _is_stage_call(script), f"{script} is not a comment header and one `{EXEC} ...` call; not run"
    run = f"{script.parent.parent.name}-{script.parent.name}"  # training/terrain-teacher/b7 -> terrain-teacher-b7
    existed = [(REPO / "runs" / run).exists(), (REPO / "runs" / f"{run}.log").exists()]
    p = _bash(script)
    if p.returncode == 1 and ("none of the start checkpoints exists" in p.stderr or "could not be opened" in p.stderr):
        # this checkout lacks what the stage starts from (B12's origin is B11's run; a fresh clone has no runs/):
        # a real run would stop there too. Check its command in a root that has them (placeholders).
        root = tmp_path / "root"
        (root / "runs").mkdir(parents=True)
        if "from: " in p.stderr:
            for start in shlex.split(p.stderr.split("from: ", 1)[1]):
                (root / start).parent.mkdir(parents=True, exist_ok=True)
                (root / start).write_text("placeholder")
        p = _bash(script, PRIOR_STAGE_ROOT=str(root))
    assert p.returncode == 0, p.stderr
    words = _train_words(p.stdout, run)
    assert words[words.index("--preset") + 1]
    assert words[words.index("--out") + 1] == f"runs/{run}"
    assert int(words[words.index("--iterations") + 1]) > 0
    if script.name in STARTED_WITH_INIT:
        assert "--init" in words and "--resume" not in words
    else:
        fresh_init = "--init-when-fresh" in script.read_text() and "--init" in words  # S2 without its checkpoint
        assert "--resume" in words or fresh_init
    assert [(REPO / "runs" / run).exists(), (REPO / "runs" / f"{run}.log").exists()] == existed  # dry: untouched


def _tree(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*"))


def test_stage_seeds_from_the_first_existing_start(tmp_path: Path):
    for f in ("b/second.pt", "c/third.pt"):  # a/first.pt missing
        (tmp_path / f).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / f).write_text("x")
    before = _tree(tmp_path)
    args = ["some-preset", "myrun", "10", "a/first.pt", "b/second.pt", "c/third.pt", "--", "--resume",
            "--set", "a.b=has space"]
    p = _bash(STAGE, *args, PRIOR_STAGE_ROOT=str(tmp_path))
    assert p.returncode == 0, p.stderr
    lines = p.stdout.splitlines()
    assert "mkdir -p runs/myrun/checkpoints" in lines
    assert [x for x in lines if x.startswith("cp ")] == ["cp b/second.pt runs/myrun/checkpoints/latest.pt"]
    assert _train_words(p.stdout, "myrun") == ["--preset", "some-preset", "--out", "runs/myrun", "--iterations", "10",
                                               "--resume", "--set", "a.b=has space"]
    assert _tree(tmp_path) == before  # a dry run creates nothing

    # --convert: a start after the first is converted, not copied
    p = _bash(STAGE, "--convert", "conv.py", *args, PRIOR_STAGE_ROOT=str(tmp_path))
    assert ".venv/bin/python conv.py b/second.pt runs/myrun/checkpoints/latest.pt" in p.stdout.splitlines()
    assert not [x for x in p.stdout.splitlines() if x.startswith("cp ")]

    # the run's own latest.pt, when there, is resumed as it is
    (tmp_path / "runs/myrun/checkpoints").mkdir(parents=True)
    (tmp_path / "runs/myrun/checkpoints/latest.pt").write_text("x")
    p = _bash(STAGE, *args, PRIOR_STAGE_ROOT=str(tmp_path))
    assert p.returncode == 0 and not [x for x in p.stdout.splitlines() if x.startswith(("cp ", ".venv/bin/python c"))]


def test_stage_without_any_start(tmp_path: Path):
    (tmp_path / "runs").mkdir()
    args = ["p", "r", "5", "missing/one.pt", "missing/two.pt", "--", "--resume"]
    p = _bash(STAGE, *args, PRIOR_STAGE_ROOT=str(tmp_path))
    assert p.returncode == 1 and "none of the start checkpoints exists" in p.stderr and "missing/two.pt" in p.stderr
    p = _bash(STAGE, "--fresh-ok", *args, PRIOR_STAGE_ROOT=str(tmp_path))
    assert p.returncode == 0 and "--resume" in _train_words(p.stdout, "r")
    p = _bash(STAGE, "--init-when-fresh", "w/s1.pt", *args, PRIOR_STAGE_ROOT=str(tmp_path))
    assert p.returncode == 0 and _train_words(p.stdout, "r")[-2:] == ["--init", "w/s1.pt"]
    assert _tree(tmp_path) == ["runs"]


@pytest.mark.parametrize("args, message", [
    (["p", "r", "10", "a.pt", "--resume"], "missing '--'"),
    (["p", "r", "10x", "a.pt", "--", "--resume"], "ITERATIONS must be a non-negative integer, got '10x'"),
    (["p", "r"], "PRESET, RUN and ITERATIONS are required"),
    (["--nope", "p", "r", "10", "--"], "unknown option '--nope'"),
])
def test_stage_usage_errors_exit_2(args: list[str], message: str, tmp_path: Path):
    p = _bash(STAGE, *args, PRIOR_STAGE_ROOT=str(tmp_path))
    assert p.returncode == 2 and message in p.stderr and "usage: training/stage.sh" in p.stderr, p.stderr
    assert p.stdout == "" and _tree(tmp_path) == []


def test_an_unknown_dry_run_value_runs_nothing(tmp_path: Path):
    p = _bash(STAGE, "p", "r", "10", "--", PRIOR_STAGE_ROOT=str(tmp_path), PRIOR_STAGE_DRY_RUN="yes")
    assert p.returncode == 2 and "PRIOR_STAGE_DRY_RUN must be 1" in p.stderr and _tree(tmp_path) == []
