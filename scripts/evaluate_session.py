"""A later session of a synthetic identity (glasses, another light, another room): tracked with and without a few
annotated frames of it in the model, as ``facemap fit``'s message advises.

    .venv/bin/python scripts/evaluate_session.py [--identities 7,22,31] [--workdir DIR]

Per identity, with the ``facemap`` commands a user runs (printed as they run):

* ``facemap synth`` the training take (session 1), a performance of session 1, and the same performance in
  session 2 with 5 keyframes (``--session 2 --keyframes 5``: 5 frames' landmarks, spread over the take);
* ``facemap build`` from the training take alone, then with the 5 keyframes as a second clip without labels,
  then with 5 of session 2's neutral frames as a clip labelled ``neutral``;
* ``facemap fit`` session 2 (and session 1) with each model: frames lost, and the lowest and median Pearson r of
  Table 1's ten actions against the truth (over the tracked frames; an action that reads a constant counts as 0).

Prints a markdown table (docs/figures.md, "New session"). With ``--real``, also the real-clip stand-in: the shared
clips hold no second session of anyone, so person C's first half (``facemap label`` labels, as tests/conftest.py's
``person_c_model``) is the training clip and his second half (its head motion and a hand near the face) the
recording to track, with and without the landmarks of 5 of its frames as a second clip without labels: frames
lost and the landmarks' error against the reference landmarks (inter-ocular distances; median and 90th
percentile over the tracked frames).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from facemap_core.evaluate.metrics import trajectory_correlations  # noqa: E402
from facemap_core.io.trajectories import read_trajectories  # noqa: E402

FACEMAP = [sys.executable, "-m", "facemap_core.cli", "--quiet"]


def facemap(*args: object, ok: bool = True) -> subprocess.CompletedProcess:
    cmd = [str(a) for a in args]
    print("$ facemap " + " ".join(cmd), flush=True)
    p = subprocess.run([*FACEMAP, *cmd], capture_output=True, text=True)
    if ok and p.returncode != 0:
        raise SystemExit(p.stderr)
    return p


def neutral_keyframes(take: Path, out: Path, count: int = 5) -> None:
    """``count`` frames of the take where the truth is nearest rest, spread over it, as a landmarks CSV."""
    truth = read_trajectories(take / "truth.csv").values
    lines = (take / "landmarks.csv").read_text().splitlines()
    parts = np.array_split(np.arange(len(truth)), count)
    picks = [int(p[np.argmin(truth[p].sum(axis=1))]) for p in parts]
    out.write_text("\n".join([lines[0], *(lines[1 + f] for f in picks)]) + "\n")


def score(trajectories: Path, truth: Path) -> tuple[int, float, float]:
    """(frames lost, lowest r, median r) of a fitted take against its truth."""
    tr = read_trajectories(trajectories)
    t = read_trajectories(truth)
    lost = int(np.asarray(tr.extra.get("lost", np.zeros(len(tr.frames)))).astype(bool).sum())
    r = trajectory_correlations(tr, t)  # by name: the truth's ten actions of Table 1
    vals = [v if np.isfinite(v) else 0.0 for v in r.values()]  # an action that never moves correlates with nothing
    return lost, min(vals), float(np.median(vals))


def evaluate(identity: int, work: Path) -> list[tuple[str, str, str]]:
    d = work / f"id{identity}"
    train, perf, perf2 = d / "training", d / "performance", d / "session2"
    if not (train / "video.mp4").exists():
        facemap("synth", "--identity", identity, "--take", "training", "-o", train, "--force")
        facemap("synth", "--identity", identity, "--take", "performance", "-o", perf, "--force")
        facemap("synth", "--identity", identity, "--take", "performance", "--session", 2, "--keyframes", 5,
                "-o", perf2, "--force")
    neutral_keyframes(perf2, d / "session2_neutral.csv")
    base = ["--video", train / "video.mp4", "--landmarks", train / "landmarks.csv", "--labels", train / "labels.json"]
    models = {
        "training take only": [],
        "+ 5 keyframes of session 2, no labels": ["--video", perf2 / "video.mp4", "--landmarks",
                                                  perf2 / "keyframes.csv"],
        "+ 5 neutral frames of session 2, `--labels neutral`": ["--video", perf2 / "video.mp4", "--landmarks",
                                                                d / "session2_neutral.csv", "--labels", "neutral"],
    }
    rows = []
    for k, (what, extra) in enumerate(models.items()):
        m = d / f"model{k}.npz"
        if not m.exists():
            facemap("build", *base, *extra, "-o", m, "--force")
        cells = []
        for take in (perf2, perf):
            out = d / f"fit{k}_{take.name}.csv"
            p = facemap("fit", m, take / "video.mp4", "-o", out, "--force", ok=False)
            if p.returncode != 0:
                cells.append("no frame tracked (" + ("the model could not fit" if "could not fit" in p.stderr
                                                      else p.stderr.strip().splitlines()[-1][:60]) + ")")
                continue
            lost, lo, med = score(out, take / "truth.csv")
            cells.append(f"{lost} lost, lowest r {lo:.3f} (median {med:.3f})")
        rows.append((what, cells[0], cells[1]))
    return rows


DATA = ROOT.parent / "shared" / "data"
HALF = 382  # person C's first half: frames 0-381 (tests/conftest.py's PERSON_C_HALF)


def landmark_error(fitted: Path, reference: Path, first: int) -> tuple[int, float, float]:
    """(frames lost, median and 90th-percentile landmark error in inter-ocular distances) of ``fitted``
    (frames numbered from 0 at the reference's frame ``first``) against the reference landmarks."""
    from facemap_core.io.landmark_formats import read_landmarks

    got = read_landmarks(fitted).reindex().points
    ref = read_landmarks(reference).reindex().points[first:first + len(got)]
    ok = np.isfinite(got).all(axis=(1, 2)) & np.isfinite(ref).all(axis=(1, 2))
    iod = np.linalg.norm(ref[ok, 45] - ref[ok, 36], axis=1)
    err = np.linalg.norm(got[ok] - ref[ok], axis=2).mean(axis=1) / iod
    return int(len(got) - ok.sum()), float(np.median(err)), float(np.percentile(err, 90))


def evaluate_real(work: Path) -> list[tuple[str, str]]:
    import cv2

    video, ref = DATA / "person_c_take1.mp4", DATA / "person_c_take1.landmarks68.csv"
    d = work / "person_c"
    d.mkdir(parents=True, exist_ok=True)
    rows = ref.read_text().splitlines()
    (d / "first_half.csv").write_text("\n".join(rows[:1 + HALF]) + "\n")
    picks = np.linspace(HALF, len(rows) - 2, 5).round().astype(int)
    (d / "five.csv").write_text("\n".join([rows[0], *(rows[1 + f] for f in picks)]) + "\n")
    second = d / "second_half.mp4"
    if not second.exists():
        cap = cv2.VideoCapture(str(video))
        w = None
        for i in range(len(rows) - 1):
            ok, img = cap.read()
            if not ok:
                break
            if i >= HALF:
                if w is None:
                    w = cv2.VideoWriter(str(second), cv2.VideoWriter_fourcc(*"mp4v"), 25.0,
                                        (img.shape[1], img.shape[0]))
                w.write(img)
        cap.release()
        assert w is not None
        w.release()
    if not (d / "labels.json").exists():
        facemap("label", video, "--landmarks", d / "first_half.csv", "-o", d / "labels.json", "--force")
    base = ["--video", video, "--landmarks", d / "first_half.csv", "--labels", d / "labels.json", "--scheme",
            "ibug68", "--every", 2]
    out = []
    for k, (what, extra) in enumerate({"first half only": [],
                                       "+ 5 annotated frames of the second half, no labels":
                                           ["--video", video, "--landmarks", d / "five.csv"]}.items()):
        m = d / f"model{k}.npz"
        if not m.exists():
            facemap("build", *base, *extra, "-o", m, "--force")
        lm = d / f"fit{k}.landmarks.csv"
        facemap("fit", m, second, "-o", d / f"fit{k}.csv", "--landmarks-out", lm, "--force")
        lost, med, p90 = landmark_error(lm, ref, HALF)
        out.append((what, f"{lost} lost of {len(rows) - 1 - HALF}, landmark error median {med:.3f}, "
                          f"90th percentile {p90:.3f} IOD"))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--identities", default="7,22,31")
    ap.add_argument("--workdir", default=None, help="keep the takes and models here (default: a temporary folder)")
    ap.add_argument("--real", action="store_true", help="also person C's second half (the real-clip stand-in)")
    ap.add_argument("--real-only", action="store_true", help="only person C's second half")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(args.workdir or tmp)
        table = {} if args.real_only else {i: evaluate(int(i), work) for i in args.identities.split(",")}
        real = evaluate_real(work) if args.real or args.real_only else []
    print("\n| identity | model | session 2 (glasses, light, room) | session 1 |")
    print("|---|---|---|---|")
    for i, rows in table.items():
        for what, s2, s1 in rows:
            print(f"| {i} | {what} | {s2} | {s1} |")
    if real:
        print("\n| person C, second half | tracked |")
        print("|---|---|")
        for what, cell in real:
            print(f"| {what} | {cell} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
