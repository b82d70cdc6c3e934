"""``facemap batch``: a LocalCluster run equals a serial one, re-runs skip, --force redoes, bad rows are reported
against their line, and a take whose worker is killed is redone with nothing half-written left."""

from __future__ import annotations

import importlib.util
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from facemap_core.batch import MARKER, is_complete, read_takes
from facemap_core.cli.main import main

pytest.importorskip("distributed")

# bpy is looked for, not imported: the test process is the batch's client, which must never import it
pytestmark = [pytest.mark.blender,
              pytest.mark.skipif(importlib.util.find_spec("bpy") is None, reason="needs the bpy module")]

SEEDS = (1, 2, 5)
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module", autouse=True)
def _environment_kept() -> object:
    """A dask cluster started in this process sets OMP_NUM_THREADS=1 in its environment; later tests' subprocesses
    would inherit it (and compute with other thread counts than the test process): put the environment back."""
    before = dict(os.environ)
    yield
    os.environ.clear()
    os.environ.update(before)


@pytest.fixture(scope="module")
def takes_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from facemap_core.synth import make_take, write_take

    d = tmp_path_factory.mktemp("batch")
    write_take(make_take(1, "training", n_frames=60, size=(128, 128)), d / "training")
    assert main(["--quiet", "build", "--video", str(d / "training/video.mp4"), "--landmarks",
                 str(d / "training/landmarks.csv"), "--labels", str(d / "training/labels.json"),
                 "-o", str(d / "model.npz")]) == 0
    for s in SEEDS:
        write_take(make_take(1, "performance", seed=s, n_frames=16, size=(128, 128)), d / f"perf{s}")
    (d / "takes.csv").write_text("video,model\n" + "".join(f"perf{s}/video.mp4,model.npz\n" for s in SEEDS))
    return d


def _files(out: Path) -> dict[str, bytes]:
    """Every take's trajectories and weights CSV (the frame-by-frame results)."""
    return {str(p.relative_to(out)): p.read_bytes() for p in sorted(out.glob("*/*.csv"))}


def _no_leftovers(out: Path) -> None:
    assert not [p.name for p in out.iterdir() if p.name.startswith(".")], "half-written work folders left behind"


def test_parallel_equals_serial_rerun_skips_force_redoes(takes_dir: Path, tmp_path: Path,
                                                           capsys: pytest.CaptureFixture) -> None:
    had_bpy = "bpy" in sys.modules
    csv = str(takes_dir / "takes.csv")
    serial, parallel = tmp_path / "serial", tmp_path / "parallel"
    assert main(["--quiet", "batch", csv, "-o", str(serial), "--workers", "1"]) == 0
    assert main(["--quiet", "batch", csv, "-o", str(parallel), "--workers", "2"]) == 0
    if not had_bpy:  # the client (this process) never imported Blender; the workers did
        assert "bpy" not in sys.modules
    names = [f"perf{s}_video" for s in SEEDS]
    for out in (serial, parallel):
        assert sorted(p.name for p in out.iterdir()) == names
        for n in names:
            assert is_complete(out, n)
            assert {p.name for p in (out / n).iterdir()} == {"trajectories.csv", f"{n}.blend", f"{n}.glb",
                                                             f"{n}.fbx", f"{n}_weights.csv", MARKER}
    a, b = _files(serial), _files(parallel)
    assert len(a) == 2 * len(SEEDS) and a == b
    assert len((serial / names[0] / "trajectories.csv").read_text().splitlines()) == 17
    assert "head_roll" in (serial / names[0] / "trajectories.csv").read_text().splitlines()[0]  # fit's own writer

    capsys.readouterr()
    mtimes = {p: p.stat().st_mtime_ns for p in parallel.glob("*/*")}
    assert main(["--quiet", "batch", csv, "-o", str(parallel)]) == 0
    out = capsys.readouterr().out
    assert out.count("complete from an earlier run") == len(SEEDS) and f"0 take(s) done, {len(SEEDS)} skipped" in out
    assert {p: p.stat().st_mtime_ns for p in parallel.glob("*/*")} == mtimes

    assert main(["--quiet", "batch", csv, "-o", str(parallel), "--workers", "2", "--force"]) == 0
    out = capsys.readouterr().out
    assert f"{len(SEEDS)} take(s) done, 0 skipped" in out
    assert all(p.stat().st_mtime_ns != t for p, t in mtimes.items() if p.exists())
    assert _files(parallel) == a
    _no_leftovers(parallel)


def test_bad_rows_are_reported_against_their_line(takes_dir: Path, tmp_path: Path,
                                                  capsys: pytest.CaptureFixture) -> None:
    d = tmp_path / "list"
    d.mkdir()
    (d / "broken.npz").write_text("not a model\n")
    (d / "takes.csv").write_text(
        "video,model\n"
        f"{takes_dir}/perf1/video.mp4,{takes_dir}/model.npz\n"
        f"{takes_dir}/nowhere.mp4,{takes_dir}/model.npz\n"
        f"{takes_dir}/perf2/video.mp4,missing.npz\n"
        f"{takes_dir}/perf2/video.mp4,broken.npz\n")
    takes, problems = read_takes(d / "takes.csv")
    assert [t.row for t in takes] == [2] and [p.row for p in problems] == [3, 4, 5]
    out = tmp_path / "out"
    assert main(["--quiet", "batch", str(d / "takes.csv"), "-o", str(out), "--workers", "1"]) == 1
    cap = capsys.readouterr()
    csv = str(d / "takes.csv")
    assert f"{csv}:3: no such video" in cap.err
    assert f"{csv}:4: no such model" in cap.err
    assert f"{csv}:5: model " in cap.err and "not a FaceMap model" in cap.err
    assert "1 take(s) done, 0 skipped (complete), 3 failed or invalid" in cap.out
    assert is_complete(out, "perf1_video")


def _kill_the_worker_writing(proc: subprocess.Popen, out: Path, take: str) -> int:
    """Wait until one of ``proc``'s processes (a dask worker) has ``take``'s half-written trajectories open in its
    hidden work folder, then SIGKILL that process; returns its pid."""
    import psutil

    deadline = time.monotonic() + 600  # a guard against a hung batch, not a measure of speed
    while time.monotonic() < deadline and proc.poll() is None:
        partial = {str(p.resolve()) for p in out.glob(f".{take}.*.partial/.trajectories.csv.partial")}
        for child in psutil.Process(proc.pid).children(recursive=True) if partial else ():
            try:
                if any(f.path in partial for f in child.open_files()):
                    os.kill(child.pid, signal.SIGKILL)
                    return child.pid
            except (psutil.NoSuchProcess, psutil.AccessDenied):
                continue
        time.sleep(0.02)
    raise AssertionError(f"no worker was seen writing {take}")


def _alive(pid: int) -> bool:
    import psutil

    try:
        return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


def test_a_killed_worker_is_redone_and_leaves_nothing_half_written(takes_dir: Path, tmp_path: Path) -> None:
    """The test kills the worker process in the middle of a take (its fit is writing the take's trajectories):
    the scheduler runs the take again on a new worker, every take finishes and no work folder is left."""
    (tmp_path / "takes.csv").write_text("video,model,take\n" + "".join(
        f"{takes_dir}/perf{s}/video.mp4,{takes_dir}/model.npz,perf{s}\n" for s in (1, 2)))
    out = tmp_path / "out"
    env = dict(os.environ, PYTHONPATH=str(ROOT), FACEMAP_PROGRESS="0")
    with open(tmp_path / "stdout", "w") as so, open(tmp_path / "stderr", "w") as se:
        proc = subprocess.Popen([sys.executable, "-m", "facemap_core.cli", "--quiet", "batch",
                                 str(tmp_path / "takes.csv"), "-o", str(out), "--workers", "1"], env=env, stdout=so,
                                stderr=se)
        try:
            killed = _kill_the_worker_writing(proc, out, "perf2")
            proc.wait(timeout=600)
        finally:
            if proc.poll() is None:
                proc.kill()
    stdout, stderr = (tmp_path / "stdout").read_text(), (tmp_path / "stderr").read_text()
    assert proc.returncode == 0, stdout + stderr
    assert not _alive(killed)
    assert "2 take(s) done, 0 skipped (complete), 0 failed or invalid" in stdout
    for name in ("perf1", "perf2"):
        assert is_complete(out, name)
        assert _files(out)[f"{name}/trajectories.csv"].decode().count("\n") == 17
    _no_leftovers(out)


def _blend_without_shape_keys(path: Path) -> None:
    """A .blend whose object 'Plain' is a mesh with no shape keys (written by a separate bpy process)."""
    code = ("import bpy\nbpy.ops.wm.read_factory_settings(use_empty=True)\n"
            "me = bpy.data.meshes.new('plain'); me.from_pydata([(0,0,0),(1,0,0),(0,1,0)], [], [(0,1,2)])\n"
            "ob = bpy.data.objects.new('Plain', me); bpy.context.scene.collection.objects.link(ob)\n"
            f"bpy.ops.wm.save_as_mainfile(filepath={str(path)!r})\n")
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)


def test_a_rig_object_without_shape_keys_fails_its_row_only(takes_dir: Path, tmp_path: Path,
                                                             capsys: pytest.CaptureFixture) -> None:
    _blend_without_shape_keys(tmp_path / "plain.blend")
    (tmp_path / "takes.csv").write_text(
        "video,model,blend,object,take\n"
        f"{takes_dir}/perf1/video.mp4,{takes_dir}/model.npz,plain.blend,Plain,rigless\n"
        f"{takes_dir}/perf2/video.mp4,{takes_dir}/model.npz,,,fine\n")
    out = tmp_path / "out"
    assert main(["--quiet", "batch", str(tmp_path / "takes.csv"), "-o", str(out), "--workers", "1"]) == 1
    cap = capsys.readouterr()
    line = next(x for x in cap.out.splitlines() if x.startswith(f"{tmp_path / 'takes.csv'}:2: rigless: FAILED"))
    assert "shape key" in line
    assert is_complete(out, "fine") and not (out / "rigless").exists()
    _no_leftovers(out)


def test_runs_on_an_existing_scheduler(takes_dir: Path, tmp_path: Path) -> None:
    """``--scheduler tcp://...``: a real ``dask scheduler`` and ``dask worker`` in their own processes."""
    import shutil
    import socket

    dask = Path(sys.executable).with_name("dask")
    if not dask.exists():
        dask = Path(shutil.which("dask") or "dask")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    address = f"tcp://127.0.0.1:{port}"
    procs = [subprocess.Popen([str(dask), "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        time.sleep(2)
        procs.append(subprocess.Popen([str(dask), "worker", address, "--nworkers", "1", "--nthreads", "1",
                                       "--no-dashboard"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        from distributed import Client

        with Client(address, timeout=60) as client:
            client.wait_for_workers(1, timeout=60)
        out = tmp_path / "out"
        assert main(["--quiet", "batch", str(takes_dir / "takes.csv"), "-o", str(out), "--scheduler", address]) == 0
        for s in SEEDS:
            assert is_complete(out, f"perf{s}_video")
        serial = tmp_path / "serial"
        assert main(["--quiet", "batch", str(takes_dir / "takes.csv"), "-o", str(serial), "--workers", "1"]) == 0
        assert _files(out) == _files(serial)
        _no_leftovers(out)
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
