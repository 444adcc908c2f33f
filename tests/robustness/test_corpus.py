"""Every malformed input through every command that takes it: exit code 2, one line naming the file and the
problem, no traceback, nothing written (see :mod:`tests.robustness.corpus`)."""

from __future__ import annotations

import tempfile
from pathlib import Path

import pytest

from mirrorstereo.cli import main
from tests.robustness.corpus import CASES, pairs

PAIRS = pairs()


def _snapshot(folder: Path) -> dict[str, tuple[int, int]]:
    return {str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns)
            for p in folder.rglob("*") if p.is_file()}


def _can_write(folder: Path) -> bool:
    try:
        with tempfile.TemporaryFile(dir=folder):
            return True
    except OSError:
        return False


def _run(runner: str, argv: list[str]) -> int:
    if runner == "mirrorstereo":
        return main(argv)
    if runner == "export":
        from export.__main__ import main as export_main

        return export_main(argv)
    from mirrorstereo.refine.lightning import main as train_main

    with pytest.raises(SystemExit) as exit_info:
        train_main(argv)
    return exit_info.value.code


def test_corpus_is_large_enough():
    assert len(CASES) >= 30 and len(PAIRS) >= 100


@pytest.mark.parametrize("case, command", PAIRS, ids=[f"{c.kind}-{c.name}-{m.name}" for c, m in PAIRS])
def test_bad_input_is_one_line_and_exit_2(case, command, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)  # anything written relative to the working folder lands in the snapshot
    monkeypatch.setattr("sys.argv", ["mirrorstereo"])
    monkeypatch.setenv("MIRRORSTEREO_CACHE", str(tmp_path / "cache"))
    bad = case.make(tmp_path)
    if bad.parts[:2] == ("/", "sys") and _can_write(Path("/sys")):
        pytest.skip("/sys accepts new files here")
    argv = command.argv(bad, tmp_path)
    capsys.readouterr()  # set-up output (the session bundle is built on first use)
    before = _snapshot(tmp_path)
    code = _run(command.runner, argv)
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2, err
    assert len(lines) == 1 and "Traceback" not in err, err
    name = bad.name if len(bad.name) < 100 else bad.name[:40]
    assert name in lines[0], lines[0]
    assert case.problem.lower() in lines[0].lower(), lines[0]
    assert _snapshot(tmp_path) == before  # nothing written, nothing changed
    assert not (Path("/sys") / "mirrorstereo-robustness").exists()
