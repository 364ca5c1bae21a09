"""The lightnet coordinator service: the HTTP API over the job library (``lightnet.services.jobs``)."""

from .app import create_app
from .settings import AppSettings

__all__ = ["AppSettings", "create_app"]
