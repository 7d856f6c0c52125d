"""The exceptions of vgd_ros: one base class, messages that name the bad field and value."""

from __future__ import annotations

__all__ = [
    "BagError",
    "CalibrationError",
    "ConfigError",
    "DatasetError",
    "ImageMismatchError",
    "MessageError",
    "VgdError",
]


class VgdError(Exception):
    """Base class of every error vgd_ros raises on purpose."""


class BagError(VgdError):
    """A bag that cannot be read or written (missing, truncated, lacking a topic)."""


class DatasetError(VgdError):
    """An input dataset (images and calibration files) that cannot be imported."""


class CalibrationError(VgdError):
    """A camera calibration that is not a valid camera."""


class MessageError(VgdError):
    """A ROS message whose content is inconsistent (size, encoding, NaN)."""


class ConfigError(VgdError):
    """A configuration file or parameter value that is not valid."""


class ImageMismatchError(MessageError, ValueError):
    """An image that does not fit what its camera expects.

    ``cause`` is ``"size"`` (width or height differ from the calibration or the learned
    background), ``"channels"`` (a channel count that differs from the learned background:
    mono8 after bgr8) or ``"encoding"`` (pixels of a type the consumer cannot read: float
    camera frames, colour silhouettes), so a caller can count and report each cause once.
    """

    def __init__(self, message: str, cause: str) -> None:
        super().__init__(message)
        self.cause = cause
