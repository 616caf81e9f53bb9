"""Fly it live: the real-time session (:mod:`.session`) and the browser page (:mod:`.page`)."""

from safeteleop.apps.live.page import LivePage, SessionView
from safeteleop.apps.live.session import INPUTS, InputChannel, LiveSession, LoopStats

__all__ = ["INPUTS", "InputChannel", "LivePage", "LiveSession", "LoopStats", "SessionView"]
