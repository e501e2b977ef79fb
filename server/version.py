"""The installed version of the service."""

from importlib.metadata import PackageNotFoundError, version

try:
    VERSION = version("agv-twin")
except PackageNotFoundError:  # running from a source tree that was never installed
    VERSION = "0.0.0"
