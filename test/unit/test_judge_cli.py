"""flycam-judge: run() outputs, main() exit codes and messages, figures."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from bagfixtures import (
    BORDER_CASE_DETECTION_RATIOS,
    BORDER_CASE_RATIOS,
    SCENARIO_YAML,
    VERSION,
    border_case_detections,
    border_case_ground_truth,
    write_run,
)

from flycam_tools.bag import GROUND_TRUTH_TOPIC, open_run_writer
from flycam_tools.judge import default_output_dir, main, run
from flycam_tools.metrics import SERIES_COLUMNS, SUMMARY_KEYS

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
SEED = 5


@pytest.fixture(scope="module")
def judged(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, object]]:
    """The border-case bag judged once (with figures) for the tests that only read the outputs."""
    base = tmp_path_factory.mktemp("judged")
    bag = write_run(base / "run", border_case_ground_truth(), border_case_detections())
    report = run(bag, base / "out")
    return base / "out", report


def test_report_json(judged: tuple[Path, dict[str, object]]) -> None:
    out, report = judged
    on_disk = json.loads((out / "report.json").read_text())
    assert on_disk == report
    for key in SUMMARY_KEYS:
        assert key in on_disk
    assert on_disk["view_ratio_mean"] == 0.625
    assert on_disk["view_ratio_min"] == 0.25
    assert on_disk["first_step_below_one"] == 1
    assert on_disk["detection_ratio_mean"] == 0.4375
    assert on_disk["detection_ratio_min"] == 0.0
    assert on_disk["steps"] == 4 and on_disk["n_cameras"] == 4
    assert on_disk["scenario"] == {"name": "border_case", "n_drones": 4, "trajectory": "static"}
    assert on_disk["version"] == VERSION
    assert "/clock" in on_disk["missing_topics"] and GROUND_TRUTH_TOPIC not in on_disk["missing_topics"]
    assert on_disk["message_counts"][GROUND_TRUTH_TOPIC] == 4
    assert on_disk["figures"] == ["ratio.png", "cameras.png", "speeds.png", "formation.png", "top_view.png"]
    assert on_disk["run_status"] is None  # the fixture bag does not say (bags before the recorder wrote it)


def test_steps_csv(judged: tuple[Path, dict[str, object]]) -> None:
    out, _ = judged
    with (out / "steps.csv").open() as stream:
        rows = list(csv.DictReader(stream))
    cameras = [f"{kind}_fc{i}" for kind in ("visible", "detected") for i in (1, 2, 3, 4)]
    assert list(rows[0]) == [*SERIES_COLUMNS, *cameras]
    assert [int(r["step"]) for r in rows] == [0, 1, 2, 3]
    assert [float(r["view_ratio"]) for r in rows] == list(BORDER_CASE_RATIOS)
    assert [float(r["detection_ratio"]) for r in rows] == list(BORDER_CASE_DETECTION_RATIOS)
    assert [float(r["formation_speed"]) for r in rows] == [5.0] * 4
    np.testing.assert_allclose([float(r["time"]) for r in rows], [0.0, 0.04, 0.08, 0.12], atol=1e-12)


def test_figures_are_pngs(judged: tuple[Path, dict[str, object]]) -> None:
    out, report = judged
    figures = report["figures"]
    assert isinstance(figures, list)
    for name in figures:
        data = (out / name).read_bytes()
        assert data.startswith(PNG_MAGIC), name
        assert len(data) > 10_000, name  # a real plot, not an empty canvas


def test_main_prints_summary_ratio_first(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = write_run(tmp_path / "run", border_case_ground_truth(), border_case_detections())
    assert main([str(bag), "--out", str(tmp_path / "o"), "--no-figures"]) == 0
    captured = capsys.readouterr()
    lines = captured.out.splitlines()
    assert lines[0].startswith("view ratio")
    assert "mean 0.625" in lines[0] and "min 0.250" in lines[0] and "first below 1 at step 1" in lines[0]
    assert "detection ratio" in lines[1] and "mean 0.438" in lines[1]
    assert len(lines) <= 16
    assert captured.err == ""
    assert not list((tmp_path / "o").glob("*.png"))


def test_default_output_dir_is_beside_the_bag(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = write_run(tmp_path / "lt6", border_case_ground_truth(), None)
    assert default_output_dir(bag) == tmp_path / "lt6_judge"
    assert main([str(bag), "--no-figures"]) == 0
    assert (tmp_path / "lt6_judge" / "report.json").is_file()
    assert str(tmp_path / "lt6_judge") in capsys.readouterr().out


def test_no_ground_truth_gives_detection_measures(tmp_path: Path) -> None:
    bag = write_run(tmp_path / "run", None, border_case_detections())
    report = run(bag, tmp_path / "out")
    assert report["view_ratio_mean"] is None and report["view_ratio_min"] is None
    assert report["first_step_below_one"] is None
    assert report["detection_ratio_mean"] == 0.4375
    assert GROUND_TRUTH_TOPIC in report["missing_topics"]
    assert report["figures"] == ["ratio.png", "cameras.png"]
    with (tmp_path / "out" / "steps.csv").open() as stream:
        rows = list(csv.DictReader(stream))
    assert [r["view_ratio"] for r in rows] == ["", "", "", ""]
    assert [float(r["detection_ratio"]) for r in rows] == list(BORDER_CASE_DETECTION_RATIOS)


def _missing(tmp: Path) -> Path:
    return tmp / "nope"


def _random(tmp: Path) -> Path:
    path = tmp / "noise.mcap"
    path.write_bytes(np.random.default_rng(SEED).bytes(2048))
    return path


def _truncated(tmp: Path) -> Path:
    bag = write_run(tmp / "cut", border_case_ground_truth(), border_case_detections())
    mcap = next(bag.glob("*.mcap"))
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) // 2])
    return bag


def _empty(tmp: Path) -> Path:
    with open_run_writer(tmp / "empty", scenario_yaml=SCENARIO_YAML, version=VERSION):
        pass
    return tmp / "empty"


def _wrong_schema(tmp: Path) -> Path:
    with open_run_writer(tmp / "wrong", scenario_yaml="", version="x") as writer:
        writer.write(GROUND_TRUTH_TOPIC, writer.typestore.types["std_msgs/msg/String"](data="x"), timestamp_ns=0)
    return tmp / "wrong"


def _nothing_to_judge(tmp: Path) -> Path:
    with open_run_writer(tmp / "clock_only", scenario_yaml="", version="x") as writer:
        clock = writer.typestore.types["rosgraph_msgs/msg/Clock"]
        time = writer.typestore.types["builtin_interfaces/msg/Time"]
        writer.write("/clock", clock(clock=time(sec=0, nanosec=0)), timestamp_ns=0)
    return tmp / "clock_only"


@pytest.mark.parametrize(
    ("make", "expected"),
    [
        (_missing, "no such file or directory"),
        (_random, "not an MCAP file"),
        (_truncated, "truncated MCAP file"),
        (_empty, "empty bag"),
        (_wrong_schema, "has type std_msgs/msg/String"),
        (_nothing_to_judge, "nothing to judge"),
    ],
)
def test_main_errors_are_one_line_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], make: Callable[[Path], Path], expected: str
) -> None:
    bag = make(tmp_path)
    assert main([str(bag), "--out", str(tmp_path / "out")]) == 2
    captured = capsys.readouterr()
    err_lines = captured.err.splitlines()
    assert len(err_lines) == 1, captured.err
    assert err_lines[0].startswith("flycam-judge: error: ")
    assert expected in err_lines[0]
    assert "Traceback" not in captured.err
    assert captured.out == ""
    assert not (tmp_path / "out" / "report.json").exists()


def test_unwritable_output_is_one_line_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = write_run(tmp_path / "run", border_case_ground_truth(), None)
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    assert main([str(bag), "--out", str(blocker / "sub"), "--no-figures"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "cannot write the results" in err[0]


def test_console_entry_point_in_a_subprocess(tmp_path: Path) -> None:
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.run(
        [sys.executable, "-m", "flycam_tools.judge", str(tmp_path / "missing_bag")],
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
        check=False,
    )
    assert proc.returncode == 2
    assert proc.stderr.splitlines() == [f"flycam-judge: error: {tmp_path / 'missing_bag'}: no such file or directory"]
    assert proc.stdout == ""


def test_a_closed_stdout_ends_the_judge_quietly_with_its_results_complete(tmp_path: Path) -> None:
    """`flycam-judge BAG | head`: the reader goes away before the report is printed."""
    bag = write_run(tmp_path / "run", border_case_ground_truth(), border_case_detections())
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "flycam_tools.entry", "judge", str(bag), "--out", str(tmp_path / "out"), "--no-figures"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=env,
    )
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()  # no reader: the judge's print gets EPIPE
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 141, err
    assert "Traceback" not in err and err == "", err
    assert json.loads((tmp_path / "out" / "report.json").read_text())["steps"] == 4


def test_help_documents_the_default_output_dir(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    out = " ".join(capsys.readouterr().out.split())
    assert "<BAG>_judge beside the bag" in out


# --------------------------------------------------------------------------- first contact (issue 13)


def test_steps_csv_has_each_cameras_visibility_and_detection(judged: tuple[Path, dict[str, object]]) -> None:
    """Which camera lost the target: the border case's table, camera by camera (bagfixtures docstring)."""
    out, _ = judged
    with (out / "steps.csv").open() as stream:
        rows = list(csv.DictReader(stream))
    visible = [[r[f"visible_fc{i}"] for i in (1, 2, 3, 4)] for r in rows]
    assert visible == [["1", "1", "1", "1"], ["1", "1", "0", "0"], ["1", "1", "1", "0"], ["1", "0", "0", "0"]]
    detected = [[r[f"detected_fc{i}"] for i in (1, 2, 3, 4)] for r in rows]
    # step 1: camera 2 NOT_VISIBLE, 3 DROPPED, 4 sent no message (an empty cell, not a 0)
    assert detected[0] == ["1", "1", "1", "1"]
    assert detected[1] == ["1", "0", "0", ""]
    for row in rows:  # the ratios are the means of the columns (all four cameras have a message at steps 0, 2, 3)
        vis = [int(row[f"visible_fc{i}"]) for i in (1, 2, 3, 4)]
        assert float(row["view_ratio"]) == sum(vis) / 4


def test_stopped_run_is_reported_in_output_and_report(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = write_run(tmp_path / "run", border_case_ground_truth(), border_case_detections(),
                    custom_data={"flycam.run_status": "stopped at step 4 of 200"})
    assert main([str(bag), "--out", str(tmp_path / "o"), "--no-figures"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("run stopped at step 4 of 200")
    report = json.loads((tmp_path / "o" / "report.json").read_text())
    assert report["run_status"] == "stopped at step 4 of 200"
    assert report["run"].endswith("(run stopped at step 4 of 200)")


def test_complete_run_says_nothing_about_stopping(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = write_run(tmp_path / "run", border_case_ground_truth(), border_case_detections(),
                    custom_data={"flycam.run_status": "complete"})
    assert main([str(bag), "--out", str(tmp_path / "o"), "--no-figures"]) == 0
    assert "stopped" not in capsys.readouterr().out
    assert json.loads((tmp_path / "o" / "report.json").read_text())["run_status"] == "complete"


def test_titles_name_the_run(tmp_path: Path) -> None:
    scenario = "/**:\n  ros__parameters:\n    n_cameras: 4\n    trajectory: ST\n    heading_mode: hold\n" \
               "    camera_mode: projection\n"
    bag = write_run(tmp_path / "st4" / "bag", border_case_ground_truth(), None, scenario_yaml=scenario)
    report = run(bag, tmp_path / "o", figures=False)
    assert report["run"] == "st4: ST, N = 4, heading hold, projection"
    bare = write_run(tmp_path / "lt6", border_case_ground_truth(), None)  # a bag not named "bag": its own name
    assert run(bare, tmp_path / "o2", figures=False)["run"].startswith("lt6")


def test_every_printed_measure_is_explained(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = write_run(tmp_path / "run", border_case_ground_truth(), border_case_detections())
    assert main([str(bag), "--out", str(tmp_path / "o"), "--no-figures"]) == 0
    out = capsys.readouterr().out
    for measure in ("view ratio", "detection ratio", "formation error", "centre to target", "speed"):
        assert any(line.startswith(measure) for line in out.splitlines()), measure  # the number ...
        explained = [line for line in out.splitlines() if line.startswith(f"  {measure}: ")]
        assert len(explained) == 1 and len(explained[0]) > len(measure) + 20, measure  # ... and one line on it


def test_non_empty_output_is_refused_unless_overwrite(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = write_run(tmp_path / "run", border_case_ground_truth(), border_case_detections())
    out = tmp_path / "o"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    (out / "speeds.png").write_bytes(b"an old figure")
    assert main([str(bag), "--out", str(out)]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "--out" in err[0] and "not empty" in err[0] and "--overwrite" in err[0]
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt", "speeds.png"]  # untouched
    assert main([str(bag), "--out", str(out), "--overwrite", "--no-figures"]) == 0
    # the judge's own files are replaced as a whole (no stale figure of an earlier run), others are kept
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt", "report.json", "steps.csv"]
    assert (out / "notes.txt").read_text() == "mine"


def test_default_output_dir_is_refused_when_not_empty(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = write_run(tmp_path / "lt6", border_case_ground_truth(), None)
    assert main([str(bag), "--no-figures"]) == 0
    capsys.readouterr()
    assert main([str(bag), "--no-figures"]) == 2
    err = capsys.readouterr().err
    assert "default output directory" in err and "--overwrite" in err and len(err.splitlines()) == 1
    assert main([str(bag), "--no-figures", "--overwrite"]) == 0


def test_ctrl_c_while_judging_writes_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import flycam_tools.judge as judge

    def interrupted(*_args: object, **_kwargs: object) -> Path:
        raise KeyboardInterrupt

    monkeypatch.setattr(judge, "plot_top_view", interrupted)  # the last figure: the others are written by then
    bag = write_run(tmp_path / "run", border_case_ground_truth(), border_case_detections())
    summary = tmp_path / "summary.json"
    assert main([str(bag), "--out", str(tmp_path / "o"), "--summary", str(summary)]) == 130
    captured = capsys.readouterr()
    assert captured.err.splitlines() == [f"flycam-judge: interrupted; nothing written to {tmp_path / 'o'}"]
    assert captured.out == ""
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]  # no judge folder, no staging folder, no summary


def test_ctrl_c_while_the_judge_is_still_importing_is_one_line(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The console entry imports the judge inside its own Ctrl-C guard (a second of imports)."""
    from flycam_tools import entry

    def interrupted_import(_name: str) -> object:
        raise KeyboardInterrupt

    monkeypatch.setattr(entry.importlib, "import_module", interrupted_import)
    assert entry.main(["judge", "some_bag"]) == 130
    assert capsys.readouterr().err.splitlines() == ["flycam-judge: interrupted; nothing written"]
