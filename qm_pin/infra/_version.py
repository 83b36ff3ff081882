"""The version of qm-pin: the package metadata's (``version`` in pyproject.toml), one home."""

from importlib import metadata

try:
    __version__ = metadata.version("qm-pin")
except metadata.PackageNotFoundError:  # a source tree that was never installed
    __version__ = "0+unknown"
