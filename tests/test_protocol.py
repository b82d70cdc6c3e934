"""Recording protocols: the default protocol, the file format and its errors, and ``facemap protocol``."""

from __future__ import annotations

import json
from html.parser import HTMLParser
from pathlib import Path

import cv2
import numpy as np
import pytest

from facemap_core.actions import EXPRESSIONS, read_actions_file
from facemap_core.annotate.protocol import DEFAULT_PROMPTS, default_protocol, prompt_title
from facemap_core.cli.main import main
from facemap_core.errors import FaceMapError
from facemap_core.io.protocol import parse_protocol, read_protocol, write_protocol
from facemap_core.io.video import video_fourcc


def cli(capsys: pytest.CaptureFixture[str], *args: str | Path) -> tuple[int, str, str]:
    capsys.readouterr()
    rc = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return rc, out, err


def one_error(err: str) -> str:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("facemap: error: "), err
    return lines[0]


# --------------------------------------------------------------------------- the default protocol
def test_default_protocol_prompts_each_expression_and_action_twice_with_a_neutral_after_each():
    p = default_protocol()
    segs = p.segments
    assert segs[0].is_neutral and segs[0].start_s == 0 and segs[0].duration_s == p.lead_in_s > 0
    assert all(a.end_s == b.start_s for a, b in zip(segs, segs[1:]))
    prompts = p.prompts
    assert [s.prompt for s in prompts] == [n for n in DEFAULT_PROMPTS for _ in range(2)]
    assert [s.take for s in prompts] == [1, 2] * len(DEFAULT_PROMPTS)
    for s in prompts:  # every prompt is followed by a neutral rest
        assert segs[segs.index(s) + 1].is_neutral
    by = {s.prompt: s for s in prompts}
    for e in ("happiness", "sadness", "disgust"):
        assert by[e].kind == "expression" and by[e].actions == EXPRESSIONS[e]
    assert by["left_brow_raise"].kind == "action" and by["left_brow_raise"].actions == ("left_brow_raise",)
    assert by["eyes_closed"].actions == ("left_eye_blink", "right_eye_blink")
    assert 90 <= p.duration_s <= 120  # about 1.5 to 2 minutes
    assert all(s.text for s in segs)


def test_options_set_the_prompts_timing_and_takes():
    p = default_protocol(["jaw_open", "smile"], hold_s=2.0, rest_s=1.5, lead_in_s=4.0, repetitions=3, name="short")
    assert p.name == "short" and p.lead_in_s == 4.0
    assert [(s.prompt, s.take) for s in p.prompts] == [("jaw_open", 1), ("jaw_open", 2), ("jaw_open", 3),
                                                       ("smile", 1), ("smile", 2), ("smile", 3)]
    assert {s.duration_s for s in p.prompts} == {2.0}
    assert {s.duration_s for s in p.segments[1:] if s.is_neutral} == {1.5}
    assert p.duration_s == pytest.approx(4.0 + 6 * 3.5)
    with pytest.raises(FaceMapError, match="unknown prompt 'grin'.*happiness"):
        default_protocol(["smile", "grin"])
    with pytest.raises(FaceMapError, match="named twice"):
        default_protocol(["smile", "smile"])
    with pytest.raises(FaceMapError, match="hold must be more than 0"):
        default_protocol(hold_s=0)


def test_a_protocol_reads_back_as_written(tmp_path: Path):
    p = default_protocol()
    write_protocol(tmp_path / "p.json", p)
    assert read_protocol(tmp_path / "p.json") == p
    text = (tmp_path / "p.json").read_text()
    d = json.loads(text)
    assert d["format"] == "facemap-protocol" and d["version"] == 1 and len(d["segments"]) == len(p.segments)
    assert len(text.splitlines()) > len(p.segments)  # one segment per line, readable and editable


def test_user_actions_and_expressions_are_prompted_and_carried_by_the_file(tmp_path: Path):
    (tmp_path / "mine.actions.json").write_text(json.dumps({"format": "facemap-actions", "version": 1, "actions": [
        {"name": "left_mouth_corner_pull", "region": [52, 53, 54, 55, 56, 63, 64, 65], "expression": "smirk"},
        {"name": "lip_press", "region": "mouth"}]}))
    user = read_actions_file(tmp_path / "mine.actions.json")
    p = default_protocol(["smirk", "lip_press", "smile"], user_actions=user, repetitions=1)
    assert [(s.prompt, s.kind, s.actions) for s in p.prompts] == [
        ("smirk", "expression", ("left_mouth_corner_pull",)), ("lip_press", "action", ("lip_press",)),
        ("smile", "action", ("smile",))]
    assert p.user_actions.names == ("left_mouth_corner_pull", "lip_press")
    write_protocol(tmp_path / "p.json", p)
    back = read_protocol(tmp_path / "p.json")
    assert back == p and back.action_set.get("lip_press").region == "mouth"
    # a protocol naming an action nobody defined is refused, naming the file
    d = json.loads((tmp_path / "p.json").read_text())
    del d["user_actions"]
    d["segments"][1]["prompt"] = d["segments"][1]["actions"][0] = "cheek_puff"
    (tmp_path / "q.json").write_text(json.dumps(d))
    with pytest.raises(FaceMapError, match="cheek_puff") as e:
        read_protocol(tmp_path / "q.json")
    assert str(e.value).startswith(str(tmp_path / "q.json"))


def test_kind_and_actions_follow_from_the_prompt_name():
    p = parse_protocol({"format": "facemap-protocol", "version": 1, "segments": [
        {"start_s": 0, "end_s": 1, "prompt": "neutral"},
        {"start_s": 1, "end_s": 2, "prompt": "disgust"},
        {"start_s": 2, "end_s": 3, "prompt": "jaw_open"},
        {"start_s": 3, "end_s": 4, "prompt": "surprise", "kind": "expression",
         "actions": ["surprised_forehead", "jaw_open"]}]})
    assert [(s.kind, s.actions) for s in p.segments] == [
        ("neutral", ()), ("expression", EXPRESSIONS["disgust"]), ("action", ("jaw_open",)),
        ("expression", ("surprised_forehead", "jaw_open"))]


def _doc(*segments: dict, **top) -> dict:
    return {"format": "facemap-protocol", "version": 1, **top, "segments": list(segments)}


N0 = {"start_s": 0, "end_s": 2, "prompt": "neutral"}
SMILE = {"start_s": 2, "end_s": 4, "prompt": "smile"}


@pytest.mark.parametrize("doc, phrase", [
    ("not json", "invalid JSON"),
    ({"format": "facemap-labels", "version": 1}, "not a FaceMap protocol"),
    (_doc(N0, SMILE) | {"version": 2}, "unsupported protocol version 2"),
    (_doc(N0, dict(SMILE, start_s=2.5, end_s=4)), "segment 2 starts at 2.5 s but segment 1 ends at 2 s (a gap"),
    (_doc(N0, dict(SMILE, start_s=1.0)), "an overlap"),
    (_doc(dict(N0, start_s=1)), "starts at 1 s"),
    (_doc(N0, dict(SMILE, end_s=2)), "segment 2: end_s 2 is not after start_s 2"),
    (_doc(N0, dict(SMILE, prompt="grin")), "segment 2: prompt 'grin' is neither an action"),
    (_doc(dict(N0, kind="neutral", actions=["smile"]), SMILE), "segment 1: a neutral segment labels no actions"),
    (_doc(N0, dict(SMILE, actions=["frown"])), "an action prompt labels itself"),
    (_doc(N0, dict(SMILE, colour="red")), "segment 2: unknown key(s) ['colour']"),
    (_doc(N0, dict(SMILE, take=0)), "take must be a positive whole number"),
    (_doc(N0), "no segment prompts an action or an expression"),
    (_doc(N0, dict(SMILE, prompt="grin", kind="expression")), "expression 'grin' is not one of"),
    (_doc(N0, SMILE, lead_in_s=-1), "lead_in_s"),
])
def test_a_bad_protocol_file_is_one_line_naming_the_file(tmp_path: Path, doc, phrase: str):
    path = tmp_path / "bad.json"
    path.write_text(doc if isinstance(doc, str) else json.dumps(doc))
    with pytest.raises(FaceMapError) as e:
        read_protocol(path)
    msg = str(e.value)
    assert msg.startswith(str(path)) and "\n" not in msg and phrase in msg, msg


# --------------------------------------------------------------------------- facemap protocol
class _Text(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.text: list[str] = []
        self.tags: list[str] = []

    def handle_starttag(self, tag: str, attrs) -> None:
        self.tags.append(tag)

    def handle_data(self, data: str) -> None:
        self.text.append(data)


def test_facemap_protocol_writes_the_protocol_and_its_sheet(tmp_path: Path, capsys):
    out = tmp_path / "rec"
    rc, stdout, _ = cli(capsys, "protocol", "-o", out, "--no-video")
    assert rc == 0 and "1:42 long" in stdout
    assert read_protocol(out / "protocol.json") == default_protocol()
    assert not (out / "prompts.webm").exists()
    page = _Text()
    page.feed((out / "sheet.html").read_text())
    text = " ".join(page.text)
    assert "svg" in page.tags and "table" in page.tags
    for s in default_protocol().prompts:
        assert prompt_title(s.prompt) in text and s.text in text
    assert "1:31.0-1:34.0" in text  # the first eyes-closed window's time
    png = cv2.imread(str(out / "sheet.png"))
    assert png.shape[1] == 1240 and png.shape[0] >= 1754 and png.std() > 10


def test_facemap_protocol_refuses_to_replace_and_replaces_with_force(tmp_path: Path, capsys):
    out = tmp_path / "rec"
    assert cli(capsys, "protocol", "-o", out, "--no-video", "--prompts", "smile")[0] == 0
    before = (out / "protocol.json").read_text()
    rc, _, err = cli(capsys, "protocol", "-o", out, "--no-video", "--prompts", "jaw_open")
    assert rc == 2 and "protocol.json: exists; pass --force" in one_error(err)
    assert (out / "protocol.json").read_text() == before
    rc, _, err = cli(capsys, "protocol", "-o", out, "--no-video", "--prompts", "jaw_open", "--force")
    assert rc == 0 and "note: replacing" in err
    assert [s.prompt for s in read_protocol(out / "protocol.json").prompts] == ["jaw_open", "jaw_open"]


@pytest.mark.parametrize("args, phrase", [
    (["--hold", "0"], "--hold must be more than 0"),
    (["--prompts", "smile,grin"], "--prompts: unknown prompt 'grin'"),
    (["--repetitions", "0"], "--repetitions must be at least 1"),
    (["--video-size", "100x50"], "too small"),
    (["--from", "p.json", "--prompts", "smile"], "--from takes the protocol as it is; leave out --prompts"),
    (["--actions", "missing.json"], "no such actions file"),
])
def test_bad_options_are_one_line_and_write_nothing(tmp_path: Path, capsys, args: list[str], phrase: str):
    out = tmp_path / "rec"
    rc, _, err = cli(capsys, "protocol", "-o", out, *args)
    assert rc == 2 and phrase in one_error(err)
    assert not out.exists()


def test_the_sheet_and_video_of_an_edited_protocol(tmp_path: Path, capsys):
    p = default_protocol(["jaw_open"], repetitions=1, hold_s=1.0, rest_s=1.0, lead_in_s=1.0, name="jaw")
    write_protocol(tmp_path / "mine.json", p)
    out = tmp_path / "rec"
    rc, _, _ = cli(capsys, "protocol", "-o", out, "--from", tmp_path / "mine.json", "--video-size", "320x180",
                   "--video-fps", "10")
    assert rc == 0 and read_protocol(out / "protocol.json") == p
    cap = cv2.VideoCapture(str(out / "prompts.webm"))
    frames = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        frames.append(f.astype(float))
    assert video_fourcc(out / "prompts.webm") == "VP80"
    assert len(frames) == 30 and frames[0].shape == (180, 320, 3)
    b, g, r = (frames[10][..., k].mean() for k in range(3))  # the window opens at 1 s: the green flash
    assert g > 1.5 * r and g > 1.5 * b
    assert max(frames[5][..., 1].mean(), frames[25][..., 1].mean()) < 0.6 * g  # the rests are dark
    assert np.abs(frames[16] - frames[14]).mean() > 0.5  # the countdown moves
