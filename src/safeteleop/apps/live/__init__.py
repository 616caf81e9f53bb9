"""Fly it live: the real-time session, the browser page and the page's own process."""

from safeteleop.apps.live.page import LivePage
from safeteleop.apps.live.process import PageProcess
from safeteleop.apps.live.scene import SessionView
from safeteleop.apps.live.session import INPUTS, InputChannel, LiveSession, LoopStats

__all__ = [
    "INPUTS",
    "InputChannel",
    "LivePage",
    "LiveSession",
    "LoopStats",
    "PageProcess",
    "SessionView",
]
