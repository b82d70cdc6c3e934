"""One behaviour in every command: the overwrite policy, global options anywhere, plain messages, help,
one form for one thing, and progress shown only by the CLI."""

from __future__ import annotations

import argparse
import ast
import io
import os
import stat
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from facemap_core import progress as core_progress
from facemap_core.cli import common
from facemap_core.cli.main import build_parser, main
from facemap_core.errors import FaceMapError

REPO = Path(__file__).resolve().parents[1]


def cli(capsys: pytest.CaptureFixture[str], *args: str | Path) -> tuple[int, str, str]:
    capsys.readouterr()
    rc = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return rc, out, err


def one_error(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("facemap: error: "), err
    return lines[0]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A 30-frame 128x128 synthetic training take and its action-specific model, made with the CLI."""
    d = tmp_path_factory.mktemp("tiny")
    take = d / "take"
    assert main(["synth", "--identity", "1", "--take", "training", "--frames", "30", "--size", "128x128",
                 "-o", str(take)]) == 0
    model = d / "model.npz"
    assert main(["build", "--video", str(take / "video.mp4"), "--landmarks", str(take / "landmarks.csv"),
                 "--labels", str(take / "labels.json"), "-o", str(model)]) == 0
    return {"dir": take, "video": take / "video.mp4", "landmarks": take / "landmarks.csv",
            "labels": take / "labels.json", "model": model}


def project_args(tiny: dict[str, Path], out: Path, *extra: str | Path) -> list[str | Path]:
    return ["project", tiny["model"], "--video", tiny["video"], "--landmarks", tiny["landmarks"], "-o", out, *extra]


# --------------------------------------------------------------------------- the overwrite policy
def test_synth_refuses_to_replace_a_take_then_replaces_it_with_force(tmp_path: Path, capsys):
    out = tmp_path / "take"
    assert cli(capsys, "synth", "--identity", "2", "--frames", "12", "--size", "96x96", "-o", out)[0] == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    rc, _, err = cli(capsys, "synth", "--identity", "2", "--frames", "6", "--size", "96x96", "-o", out)
    assert rc == 2
    assert one_error(err) == f"facemap: error: {out / 'video.mp4'}: exists; pass --force to replace it"
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # nothing written
    rc, _, err = cli(capsys, "synth", "--identity", "2", "--frames", "6", "--size", "96x96", "-o", out, "--force")
    assert rc == 0
    assert f"note: replacing {out / 'video.mp4'}" in err and f"note: replacing {out / 'labels.json'}" in err
    assert len((out / "landmarks.csv").read_text().splitlines()) == 1 + 6


def test_build_project_fit_label_refuse_existing_outputs(tiny: dict[str, Path], tmp_path: Path, capsys):
    precious = b"precious"
    cases: dict[str, list[str | Path]] = {
        "build": ["build", "--video", tiny["video"], "--landmarks", tiny["landmarks"], "--labels", tiny["labels"],
                  "-o", tmp_path / "m.npz"],
        "project": project_args(tiny, tmp_path / "t.csv"),
        "fit": ["fit", tiny["model"], tiny["video"], "-o", tmp_path / "f.csv"],
        "label": ["label", tiny["video"], "--landmarks", tiny["landmarks"], "-o", tmp_path / "labels.json"],
        "retarget": ["retarget", tiny["dir"] / "truth.csv", "--model", tiny["model"], "-o", tmp_path / "r.mp4"],
    }
    for name, args in cases.items():
        target = Path(args[args.index("-o") + 1])
        target.write_bytes(precious)
        rc, out, err = cli(capsys, *args)
        assert rc == 2, name
        assert one_error(err) == f"facemap: error: {target}: exists; pass --force to replace it", name
        assert target.read_bytes() == precious, name
        assert not out, name
    # a second output is checked too, before any work
    (tmp_path / "t.csv").unlink()
    (tmp_path / "c.npz").write_bytes(precious)
    rc, _, err = cli(capsys, *project_args(tiny, tmp_path / "t.csv", "--params-out", tmp_path / "c.npz"))
    assert rc == 2 and "c.npz: exists; pass --force" in one_error(err) and not (tmp_path / "t.csv").exists()


def test_force_replaces_with_a_note(tiny: dict[str, Path], tmp_path: Path, capsys):
    for name, args in {"project": project_args(tiny, tmp_path / "t.csv"),
                       "fit": ["fit", tiny["model"], tiny["video"], "-o", tmp_path / "f.csv"]}.items():
        target = Path(args[args.index("-o") + 1])
        target.write_text("old\n")
        rc, _, err = cli(capsys, *args, "--force")
        assert rc == 0, (name, err)
        assert f"note: replacing {target}" in err
        assert target.read_text().startswith("frame,time_s,"), name


def test_output_folders_are_checked_for_the_files_a_command_writes(tiny: dict[str, Path], tmp_path: Path,
                                                                  capsys):
    rep = tmp_path / "report"
    rep.mkdir()
    (rep / "notes.txt").write_text("mine")  # not a report file: no objection
    (rep / "isolation.png").write_bytes(b"old")
    rc, _, err = cli(capsys, "report", tiny["model"], "--video", tiny["video"], "--landmarks", tiny["landmarks"],
                     "--labels", tiny["labels"], "-o", rep)
    assert rc == 2 and one_error(err).endswith("isolation.png: exists; pass --force to replace it")
    assert sorted(p.name for p in rep.iterdir()) == ["isolation.png", "notes.txt"]
    png = tmp_path / "png"
    png.mkdir()
    (png / "frame_0003.png").write_bytes(b"old")
    rc, _, err = cli(capsys, "retarget", tiny["dir"] / "truth.csv", "--model", tiny["model"], "-o",
                     tmp_path / "r.mp4", "--png-dir", png)
    assert rc == 2 and "frame_0003.png: exists" in one_error(err) and not (tmp_path / "r.mp4").exists()


def test_every_command_that_writes_has_force():
    names = dict(common.commands(build_parser()))
    for name, p in names.items():
        has = any("--force" in a.option_strings for a in p._actions)
        assert has == (name != "demo"), name
    assert {"fit", "project", "synth", "build", "label", "report", "annotate", "landmarks", "retarget", "montage",
            "keyframe", "export"} <= set(names)


def test_walkthrough_keeps_edited_labels(tmp_path: Path):
    log = tmp_path / "calls.log"
    fake = tmp_path / "facemap"
    fake.write_text(f'#!/bin/sh\necho "$@" >> "{log}"\n')
    fake.chmod(fake.stat().st_mode | stat.S_IXUSR)
    video, lms, out = tmp_path / "v.mp4", tmp_path / "l.csv", tmp_path / "out"
    video.write_bytes(b"x")
    lms.write_text("x")
    env = dict(os.environ, FACEMAP=str(fake))
    script = REPO / "scripts" / "walkthrough_real.sh"
    r = subprocess.run(["bash", str(script), str(video), str(lms), str(out)], env=env, capture_output=True,
                       text=True)
    assert r.returncode == 0, r.stderr
    calls = log.read_text().splitlines()
    assert [c.split()[0] for c in calls] == ["label", "build", "report", "fit", "report", "keyframe", "export"]
    assert all("--force" in c for c in calls)
    (out / "labels.json").write_text("{}")  # the user's edits
    log.unlink()
    r = subprocess.run(["bash", str(script), str(video), str(lms), str(out)], env=env, capture_output=True,
                       text=True)
    assert r.returncode == 0 and "keeping" in r.stdout
    assert [c.split()[0] for c in log.read_text().splitlines()] == ["build", "report", "fit", "report", "keyframe",
                                                                    "export"]


def test_walkthrough_fits_and_bakes_a_new_clip_of_the_person(tmp_path: Path):
    log = tmp_path / "calls.log"
    fake = tmp_path / "facemap"
    fake.write_text(f'#!/bin/sh\necho "$@" >> "{log}"\n')
    fake.chmod(fake.stat().st_mode | stat.S_IXUSR)
    video, lms, new, out = tmp_path / "v.mp4", tmp_path / "l.csv", tmp_path / "new.mp4", tmp_path / "out"
    for f in (video, lms, new):
        f.write_text("x")
    env = dict(os.environ, FACEMAP=str(fake))
    script = REPO / "scripts" / "walkthrough_real.sh"
    r = subprocess.run(["bash", str(script), "--new", str(new), str(video), str(lms), str(out)], env=env,
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    calls = [c.split() for c in log.read_text().splitlines()]
    fit = next(c for c in calls if c[0] == "fit")
    assert fit[2] == str(new)  # the new clip is tracked, the training clip built from
    assert all(str(new) not in c for c in calls if c[0] in ("label", "build"))
    r = subprocess.run(["bash", str(script), "--new", str(tmp_path / "missing.mp4"), str(video), str(lms), str(out)],
                       env=env, capture_output=True, text=True)
    assert r.returncode == 2 and "missing.mp4" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_demo_says_once_that_it_replaces(tmp_path: Path, capsys, monkeypatch: pytest.MonkeyPatch):
    import facemap_core.cli.demo as demo

    monkeypatch.setattr(demo, "run_demo", lambda out, fast=False: 0)
    (tmp_path / "old.txt").write_text("x")
    rc, _, err = cli(capsys, "demo", "-o", tmp_path)
    assert rc == 0 and err.count("note:") == 1 and "replaces" in err


# --------------------------------------------------------------------------- global options after the command
def test_quiet_and_debug_after_the_command(tiny: dict[str, Path], tmp_path: Path, capsys):
    rc, out, _ = cli(capsys, "fit", tiny["model"], tiny["video"], "-o", tmp_path / "f.csv", "--quiet")
    assert rc == 0 and "tracked" in out
    args = build_parser().parse_args(["--quiet", "--debug", "fit", "m", "v", "-o", "x.csv"])
    assert args.quiet and args.debug  # the command's own copies do not undo the top-level ones
    args = build_parser().parse_args(["fit", "m", "v", "-o", "x.csv", "--debug"])
    assert args.debug and not args.quiet
    with pytest.raises(FaceMapError):
        main(["project", str(tmp_path / "missing.npz"), "--video", "v", "--landmarks", "l", "-o",
              str(tmp_path / "o.csv"), "--debug"])


# --------------------------------------------------------------------------- messages
def test_a_csv_given_as_the_model(tiny: dict[str, Path], tmp_path: Path, capsys):
    rc, _, err = cli(capsys, "project", tiny["landmarks"], "--video", tiny["video"], "--landmarks",
                     tiny["landmarks"], "-o", tmp_path / "t.csv")
    assert rc == 2
    assert one_error(err) == (f"facemap: error: {tiny['landmarks']}: not a FaceMap model file (expected the .npz "
                              "that `facemap build` writes)")


def test_a_video_given_as_landmarks(tiny: dict[str, Path], tmp_path: Path, capsys):
    rc, _, err = cli(capsys, "project", tiny["model"], "--video", tiny["video"], "--landmarks", tiny["video"],
                     "-o", tmp_path / "t.csv")
    line = one_error(err)
    assert rc == 2 and f"{tiny['video']}: not a text file (binary data); expected a landmarks" in line
    assert "codec" not in line and not (tmp_path / "t.csv").exists()


def test_missing_inputs_have_one_wording(tiny: dict[str, Path], tmp_path: Path, capsys):
    nope = tmp_path / "nope"
    cases = [
        ["build", "--video", tiny["video"], "--landmarks", tiny["landmarks"], "--labels", f"{nope}.json",
         "-o", tmp_path / "m.npz"],
        ["retarget", f"{nope}.csv", "--model", tiny["model"], "-o", tmp_path / "r.mp4"],
        ["fit", f"{nope}.npz", tiny["video"], "-o", tmp_path / "f.csv"],
        ["fit", tiny["model"], f"{nope}.mp4", "-o", tmp_path / "f.csv"],
        ["project", tiny["model"], "--video", tiny["video"], "--landmarks", f"{nope}.csv", "-o", tmp_path / "t.csv"],
    ]
    for args in cases:
        rc, _, err = cli(capsys, *args)
        line = one_error(err)
        assert rc == 2 and f"{nope}." in line and ": no such " in line, line
        assert "Errno" not in line and "No such file or directory" not in line, line


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs /proc")
def test_an_unwritable_output_is_a_user_error(tiny: dict[str, Path], capsys):
    for args in (project_args(tiny, "/proc/x.csv"), ["fit", tiny["model"], tiny["video"], "-o", "/proc/x.csv"]):
        rc, _, err = cli(capsys, *args)
        assert rc == 2 and one_error(err).startswith("facemap: error: cannot write /proc/x.csv: "), err
        assert "internal error" not in err


def test_unwritable_folder_is_named(tmp_path: Path):
    with pytest.raises(FaceMapError, match=r"cannot write .*x\.csv: the folder does not exist"):
        common.check_outputs(False, tmp_path / "no" / "x.csv")


# --------------------------------------------------------------------------- help
def test_every_option_of_every_command_has_help():
    parser = build_parser()
    assert all(a.help for a in parser._actions if not isinstance(a, argparse._SubParsersAction))
    for name, p in common.commands(parser):
        assert p.description and p.description.strip(), name
        for a in p._actions:
            assert a.help and a.help != argparse.SUPPRESS and a.help.strip(), (name, a.option_strings or a.dest)


# --------------------------------------------------------------------------- one form for one thing
def test_project_writes_params_in_the_forms_fit_writes(tiny: dict[str, Path], tmp_path: Path, capsys):
    for ext in (".npz", ".csv"):
        assert cli(capsys, *project_args(tiny, tmp_path / f"p{ext}.traj.csv", "--params-out",
                                         tmp_path / f"project{ext}"))[0] == 0
        assert cli(capsys, "fit", tiny["model"], tiny["video"], "-o", tmp_path / f"f{ext}.traj.csv",
                   "--params-out", tmp_path / f"fit{ext}")[0] == 0
    with np.load(tmp_path / "project.npz") as a, np.load(tmp_path / "fit.npz") as b:
        assert sorted(a.files) == sorted(b.files) == ["c", "frames"]
        for k in a.files:
            assert a[k].dtype == b[k].dtype and a[k].shape == b[k].shape, k
    p_rows = (tmp_path / "project.csv").read_text().splitlines()
    f_rows = (tmp_path / "fit.csv").read_text().splitlines()
    assert p_rows[0] == f_rows[0] and len(p_rows) == len(f_rows)
    assert len(p_rows[1].split(",")) == len(f_rows[1].split(","))
    rc, _, err = cli(capsys, *project_args(tiny, tmp_path / "t.csv", "--params-out", tmp_path / "c.npy"))
    assert rc == 2 and "--params-out must end in .csv or .npz" in one_error(err)


def test_label_checks_the_point_count_against_the_scheme_as_build_does(tiny: dict[str, Path], tmp_path: Path,
                                                                       capsys):
    from facemap_core.io.landmark_formats import read_landmarks, write_landmarks
    from facemap_core.io.landmark_set import LandmarkSet

    ls = read_landmarks(tiny["landmarks"])
    lm68 = tmp_path / "l68.csv"
    write_landmarks(lm68, LandmarkSet(ls.frames, ls.points[:, :68]))
    rc, _, label_err = cli(capsys, "label", tiny["video"], "--landmarks", lm68, "-o", tmp_path / "l.json",
                           "--scheme", "facemap77")
    assert rc == 2 and not (tmp_path / "l.json").exists()
    rc, _, build_err = cli(capsys, "build", "--video", tiny["video"], "--landmarks", lm68, "--labels",
                           tiny["labels"], "--scheme", "facemap77", "-o", tmp_path / "m.npz")
    assert rc == 2
    assert one_error(label_err) == one_error(build_err)
    assert "landmark count 68 does not match scheme facemap77" in one_error(label_err)


def test_mode_numbers_are_one_based_as_in_the_figures(tiny: dict[str, Path], tmp_path: Path, capsys):
    from facemap_core.model.storage import load_model

    rc, out, _ = cli(capsys, "build", "--video", tiny["video"], "--landmarks", tiny["landmarks"], "--labels",
                     tiny["labels"], "-o", tmp_path / "m.npz")
    assert rc == 0
    acts = load_model(tmp_path / "m.npz").actions
    for a, e in acts.modes.items():
        row = next(ln for ln in out.splitlines() if ln.split()[:1] == [a])
        assert row.split()[1:3] == ["mode", str(e.mode + 1)], row


# --------------------------------------------------------------------------- progress and notes
def test_library_progress_and_notes_are_silent_without_a_front_end(capsys):
    assert core_progress.set_bar_factory(None) is None
    bar = core_progress.Progress(3, "work")
    bar.update()
    bar.close()
    assert list(core_progress.progress([1, 2], label="x")) == [1, 2]
    core_progress.note("hello")
    assert capsys.readouterr() == ("", "")


def test_progress_delegates_to_the_installed_factory(monkeypatch: pytest.MonkeyPatch):
    monkeypatch.delenv("FACEMAP_PROGRESS", raising=False)
    made: list[tuple] = []

    class Bar:
        def __init__(self, total, label):
            made.append(("new", total, label))

        def update(self, n=1):
            made.append(("update", n))

        def close(self):
            made.append(("close",))

    old = core_progress.set_bar_factory(Bar)
    try:
        list(core_progress.progress(range(2), label="frames"))
        monkeypatch.setenv("FACEMAP_PROGRESS", "0")
        core_progress.Progress(5, "off").update()
    finally:
        core_progress.set_bar_factory(old)
    assert made == [("new", 2, "frames"), ("update", 1), ("update", 1), ("close",)]


def test_the_cli_shows_a_tqdm_bar_on_a_terminal_only(monkeypatch: pytest.MonkeyPatch):
    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    monkeypatch.delenv("FACEMAP_PROGRESS", raising=False)
    for quiet, tty in ((False, True), (True, True), (False, False)):
        err = Tty() if tty else io.StringIO()
        monkeypatch.setattr(sys, "stderr", err)
        with common.front_end(quiet):
            bar = core_progress.Progress(4, "sampling")
            bar.update(4)
            bar.close()
            core_progress.note("a note")
        text = err.getvalue()
        assert ("sampling" in text and "4/4" in text) == (tty and not quiet), (quiet, tty, text)
        assert "note: a note" in text
    core_progress.note("after")  # front_end restored the silent default
    assert "after" not in err.getvalue()


def test_no_print_in_library_code():
    offenders = []
    for path in (REPO / "facemap_core").rglob("*.py"):
        if "cli" in path.relative_to(REPO / "facemap_core").parts:
            continue
        tree = ast.parse(path.read_text())
        flushes = {id(n.func.value) for n in ast.walk(tree) if isinstance(n, ast.Call)
                   and isinstance(n.func, ast.Attribute) and n.func.attr == "flush"}  # flushing is not writing
        for node in ast.walk(tree):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "print":
                offenders.append(f"{path.relative_to(REPO)}:{node.lineno}")
            if isinstance(node, ast.Attribute) and node.attr in ("stderr", "stdout") and \
                    isinstance(node.value, ast.Name) and node.value.id == "sys" and id(node) not in flushes:
                offenders.append(f"{path.relative_to(REPO)}:{node.lineno}")
    assert offenders == []


def test_skipped_frames_note_reaches_the_terminal(tiny: dict[str, Path], tmp_path: Path, capsys):
    rows = tiny["landmarks"].read_text().splitlines()
    cells = rows[4].split(",")
    rows[4] = cells[0] + "," * (len(cells) - 1)
    lms = tmp_path / "lost.csv"
    lms.write_text("\n".join(rows) + "\n")
    rc, _, err = cli(capsys, "project", tiny["model"], "--video", tiny["video"], "--landmarks", lms,
                     "-o", tmp_path / "t.csv", "--skip-missing")
    assert rc == 0 and f"note: {lms}: left out 1 frame(s) without landmarks" in err
