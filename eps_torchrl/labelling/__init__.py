"""Labelling by people: a local web service, its SQLite label database, and ``human=web``."""

from eps_torchrl.labelling.clips import domain_png, frame_clip, navigation_clips
from eps_torchrl.labelling.labeler import WebLabeler, start_web_labeler
from eps_torchrl.labelling.server import LabellingServer
from eps_torchrl.labelling.store import CHOICES, Answer, LabelError, LabelStore

__all__ = [
    "CHOICES", "Answer", "LabelError", "LabelStore", "LabellingServer", "WebLabeler",
    "domain_png", "frame_clip", "navigation_clips", "start_web_labeler",
]
