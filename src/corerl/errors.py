"""Typed errors of corerl. Each carries one clear, user-facing message."""


class CorerlError(Exception):
    """Base class of every error corerl raises on purpose."""


class ConfigError(CorerlError, ValueError):
    """A configuration value, task name, method name or CLI flag is invalid."""


class RenderError(CorerlError, RuntimeError):
    """No working offscreen OpenGL backend could be created."""


class CheckpointError(CorerlError, RuntimeError):
    """A run folder or checkpoint is missing, incomplete or incompatible."""
