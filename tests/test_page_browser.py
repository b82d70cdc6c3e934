"""The HTML pages' videos play in a real browser (headless Chromium), and mp4v ones do not.

Chromium opens the page from a ``file://`` URL; a probe script waits for each
``<video>`` to fire ``loadeddata`` or ``error`` and writes what it saw into the
DOM, which ``--dump-dom`` hands back. Skips where ``chromium`` is not on PATH
(Debian: ``apt-get install chromium``).
"""

from __future__ import annotations

import html
import json
import re
import shutil
import subprocess
from pathlib import Path

import cv2
import numpy as np
import pytest

from facemap_core.errors import FaceMapError
from facemap_core.evaluate.page import write_html_report
from facemap_core.io.video import VideoReader, VideoWriter, codec_for, copy_video, video_fourcc

W, H, FPS, N = 64, 48, 25.0, 25  # a 1 s clip

_PROBE = """<pre id="probe">pending</pre>
<script>
(() => {
  const videos = Array.from(document.querySelectorAll("video"));
  const seen = new Array(videos.length).fill(null);
  const report = (i, event) => {
    const v = videos[i];
    seen[i] = {src: v.getAttribute("src").slice(0, 40), event: event, readyState: v.readyState,
               videoWidth: v.videoWidth, videoHeight: v.videoHeight,
               duration: Number.isFinite(v.duration) ? v.duration : null, error: v.error ? v.error.code : null};
    if (seen.every(s => s !== null)) document.getElementById("probe").textContent = JSON.stringify(seen);
  };
  videos.forEach((v, i) => {
    v.addEventListener("loadeddata", () => report(i, "loadeddata"));
    v.addEventListener("error", () => report(i, "error"));
    v.preload = "auto";
    v.load();
  });
})();
</script>
"""


def _browser() -> str:
    for name in ("chromium", "chromium-browser"):
        path = shutil.which(name)
        if path:
            return path
    pytest.skip("chromium is not on PATH (Debian: apt-get install chromium); the browser check needs it")


def _clip(path: Path) -> Path:
    rng = np.random.default_rng(0)
    with VideoWriter(path, FPS, (W, H)) as w:
        for i in range(N):
            frame = np.full((H, W, 3), 40 + 8 * i, np.uint8)
            cv2.circle(frame, (10 + 2 * i, H // 2), 6, (255, 255, 255), -1)
            w.write(np.clip(frame + rng.integers(0, 8, frame.shape), 0, 255).astype(np.uint8))
    return path


def _probe(page: Path, tmp_path: Path) -> list[dict]:
    """Open ``page`` (with the probe script added before ``</body>``) in headless Chromium."""
    browser = _browser()
    probe = page.with_name(f"probe_{page.name}")
    text = page.read_text()
    probe.write_text(text.replace("</body>", _PROBE + "</body>") if "</body>" in text else text + _PROBE)
    cmd = [browser, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync", "--mute-audio",
           f"--user-data-dir={tmp_path / 'chromium-profile'}", "--virtual-time-budget=10000", "--dump-dom",
           probe.resolve().as_uri()]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=90)
    m = re.search(r'<pre id="probe">(.*?)</pre>', run.stdout, re.S)
    assert m and m.group(1) != "pending", (
        f"the page's videos never reported (rc {run.returncode}): {run.stdout[-400:]} {run.stderr[-800:]}")
    return json.loads(html.unescape(m.group(1)))


def _played(v: dict, size: tuple[int, int] = (W, H), duration: float = N / FPS) -> bool:
    return (v["event"] == "loadeddata" and v["readyState"] >= 2 and (v["videoWidth"], v["videoHeight"]) == size
            and v["duration"] is not None and abs(v["duration"] - duration) < 0.1)


def test_webm_round_trips(tmp_path: Path):
    assert codec_for("a.webm") == "VP80" and codec_for("a.WEBM") == "VP80"
    assert codec_for("a.mp4") == "mp4v" and codec_for("a.avi") == "mp4v"
    webm = _clip(tmp_path / "clip.webm")
    assert video_fourcc(webm) == "VP80" and not list(tmp_path.glob(".*partial*"))
    r = VideoReader(webm)
    assert (r.size, r.fps, r.frame_count) == ((W, H), FPS, N)
    assert sum(1 for _ in r) == N and not r.truncated
    mp4 = copy_video(webm, tmp_path / "copy.mp4")
    back = copy_video(mp4, tmp_path / "back.webm")
    assert video_fourcc(mp4) in ("mp4v", "FMP4") and video_fourcc(back) == "VP80"
    r = VideoReader(back)
    assert (r.size, r.fps, r.frame_count) == ((W, H), FPS, N)


def test_webm_plays_in_chromium_and_mp4v_does_not(tmp_path: Path):
    _browser()
    webm, mp4 = _clip(tmp_path / "clip.webm"), _clip(tmp_path / "clip.mp4")
    page = tmp_path / "page.html"
    page.write_text(f'<!DOCTYPE html><html><body><video src="{webm.name}"></video>'
                    f'<video src="{mp4.name}"></video></body></html>')
    good, bad = _probe(page, tmp_path)
    assert _played(good), good
    # the bug this fixes: Chromium cannot decode MPEG-4 Part 2, so the check can fail
    assert bad["event"] == "error" and bad["readyState"] == 0 and bad["videoWidth"] == 0, bad


def test_report_page_videos_play_in_chromium(tmp_path: Path):
    _browser()
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    video = _clip(elsewhere / "montage.webm")
    fig = elsewhere / "fig.png"
    cv2.imwrite(str(fig), np.zeros((10, 10, 3), np.uint8))
    out = tmp_path / "report"
    out.mkdir()
    inside = copy_video(video, out / "retarget_B.webm")
    page = write_html_report(out, [
        {"title": "Fig. 9", "figures": [(fig, "sheet")], "videos": [(video, "the montage")]},
        {"title": "Retargeting", "videos": [inside], "links": [("video", "B.mp4")]},
    ], title="Demo")
    text = page.read_text()
    assert "<script" not in text and 'src="figures/montage.webm"' in text and 'src="retarget_B.webm"' in text
    assert (out / "figures" / "montage.webm").is_file()
    videos = _probe(page, tmp_path)
    assert len(videos) == 2 and all(_played(v) for v in videos), videos


def test_report_page_refuses_mp4v(tmp_path: Path):
    mp4 = _clip(tmp_path / "clip.mp4")
    with pytest.raises(FaceMapError, match="browsers cannot play"):
        write_html_report(tmp_path / "r", [{"title": "x", "videos": [mp4]}])
    with pytest.raises(FaceMapError, match="not found"):
        write_html_report(tmp_path / "r", [{"title": "x", "videos": [tmp_path / "missing.webm"]}])
    assert not (tmp_path / "r").exists()
    webm = copy_video(mp4, tmp_path / "clip.webm")
    embedded = write_html_report(tmp_path / "r", [{"title": "x", "videos": [webm]}], embed=True).read_text()
    assert '<video src="data:video/webm;base64,' in embedded
