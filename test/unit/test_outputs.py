"""flycam_tools.outputs: --out refuses a non-empty directory; results appear whole or not at all."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest

from flycam_tools.errors import FlycamError
from flycam_tools.outputs import check_output_dir, staged_output


def test_new_or_empty_directories_are_accepted(tmp_path: Path) -> None:
    check_output_dir(tmp_path / "new", overwrite=False)
    (tmp_path / "empty").mkdir()
    check_output_dir(tmp_path / "empty", overwrite=False)


def test_non_empty_directory_needs_overwrite(tmp_path: Path) -> None:
    (tmp_path / "x").write_text("")
    with pytest.raises(FlycamError, match=r"--out .*: directory is not empty; .* --overwrite"):
        check_output_dir(tmp_path, overwrite=False)
    with pytest.raises(FlycamError, match=r"\(the default output directory\)"):
        check_output_dir(tmp_path, overwrite=False, typed=False)
    check_output_dir(tmp_path, overwrite=True)
    with pytest.raises(FlycamError, match="exists and is not a directory"):
        check_output_dir(tmp_path / "x", overwrite=True)


def test_results_move_in_only_at_the_end(tmp_path: Path) -> None:
    out = tmp_path / "out"
    with staged_output(out) as stage:
        (stage / "a.txt").write_text("a")
        assert not out.exists()  # nothing visible while the tool works
    assert sorted(p.name for p in out.iterdir()) == ["a.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no staging folder left
    umask = os.umask(0)
    os.umask(umask)
    assert out.stat().st_mode & 0o777 == 0o777 & ~umask  # the usual permissions, not mkdtemp's 0700


@pytest.mark.parametrize("error", [KeyboardInterrupt, RuntimeError])
def test_an_interruption_leaves_the_directory_as_it_was(tmp_path: Path, error: type[BaseException]) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "old.png").write_text("old")
    with pytest.raises(error), staged_output(out, owned=("*.png",)) as stage:
        (stage / "new.png").write_text("new")
        raise error
    assert sorted(p.name for p in out.iterdir()) == ["old.png"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_overwrite_replaces_the_tools_own_files_and_keeps_the_others(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    for name in ("report.json", "speeds.png", "notes.txt"):
        (out / name).write_text("old")
    with staged_output(out, owned=("report.json", "*.png")) as stage:
        (stage / "report.json").write_text("new")
        (stage / "ratio.png").write_text("new")
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt", "ratio.png", "report.json"]
    assert (out / "report.json").read_text() == "new" and (out / "notes.txt").read_text() == "old"


def test_ctrl_c_during_the_final_renames_is_held_back(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A SIGINT that arrives while the results move in does not cut the move short."""
    import flycam_tools.outputs as outputs

    real_commit = outputs._commit

    def commit_with_a_signal(staging: Path, out: Path, owned: object) -> None:
        os.kill(os.getpid(), signal.SIGINT)  # delivered now: the handler in force must hold it
        real_commit(staging, out, owned)  # type: ignore[arg-type]

    monkeypatch.setattr(outputs, "_commit", commit_with_a_signal)
    out = tmp_path / "out"
    with staged_output(out) as stage:
        (stage / "a.txt").write_text("a")
    assert (out / "a.txt").read_text() == "a"
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored afterwards
