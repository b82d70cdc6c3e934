"""Live tracking (§3.2 on a camera): sources, the live pipeline and filter, Live Link Face packets, and a
training video recorded with its protocol's prompts.

``from facemap_core.live import LivePipeline, VideoSource, CameraSource``; docs/live.md ("Scripting the
live pipeline"). Nothing here imports bpy. The names load their module on first use, so that
``live.livelink`` (stdlib + numpy) imports without OpenCV, as the Blender add-on's thin zip needs.
"""

from __future__ import annotations

import importlib
from typing import Any

_WHERE = {
    "CameraSource": "sources", "Frame": "sources", "FrameSource": "sources", "VideoSource": "sources",
    "LivePipeline": "pipeline", "LiveSample": "pipeline", "LiveStats": "pipeline",
    "LiveFilter": "smoothing", "LiveFilterSettings": "smoothing", "OneEuro": "smoothing",
    "ArkitWeights": "weights", "SampleWeights": "weights",
    "LiveLinkPacket": "livelink", "LiveLinkReceiver": "livelink", "LiveLinkSender": "livelink",
    "LiveLinkOut": "livelink", "LiveLinkTake": "livelink", "decode_packet": "livelink",
    "encode_packet": "livelink", "wire_values": "livelink",
    "PromptedRecording": "prompting", "PromptState": "prompting", "prompt_state": "prompting",
    "recorded_protocol": "prompting",
}

__all__ = sorted(_WHERE)


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(importlib.import_module(f".{_WHERE[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return __all__
