"""Feedback sources: the LLM/VLM client, CoRe's video-level labeler, offline teachers."""

from corerl.feedback.parse import VideoPreference, parse_video_preference

__all__ = ["VideoPreference", "parse_video_preference"]
