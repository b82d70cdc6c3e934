"""``facemap batch``: a LocalCluster run equals a serial one, re-runs skip, --force redoes, bad rows are reported
against their line, and a take whose worker is killed is redone with nothing half-written left."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

from facemap_core.batch import KILL_ENV, MARKER, is_complete, read_takes
from facemap_core.cli.main import main

pytest.importorskip("distributed")

# bpy is looked for, not imported: the test process is the batch's client, which must never import it
pytestmark = [pytest.mark.blender,
              pytest.mark.skipif(importlib.util.find_spec("bpy") is None, reason="needs the bpy module")]

SEEDS = (1, 2, 5)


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


def test_a_killed_worker_is_redone_and_leaves_nothing_half_written(takes_dir: Path, tmp_path: Path,
                                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    marker = tmp_path / "killed"
    monkeypatch.setenv(KILL_ENV, f"perf2={marker}")  # the job kills its worker once, after the fit
    (tmp_path / "takes.csv").write_text(f"video,model,take\n{takes_dir}/perf2/video.mp4,{takes_dir}/model.npz,perf2\n")
    out = tmp_path / "out"
    assert main(["--quiet", "batch", str(tmp_path / "takes.csv"), "-o", str(out), "--workers", "1"]) == 0
    assert marker.exists(), "the job did not kill its worker"
    assert is_complete(out, "perf2")
    _no_leftovers(out)
    assert _files(out)["perf2/trajectories.csv"].decode().count("\n") == 17


def _blend_without_shape_keys(path: Path) -> None:
    """A .blend whose object 'Plain' is a mesh with no shape keys (written by a separate bpy process)."""
    import subprocess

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
    import subprocess
    import time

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
