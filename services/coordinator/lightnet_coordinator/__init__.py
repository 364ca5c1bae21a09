"""The lightnet coordinator service: the HTTP API over the job library (``lightnet.jobs``).

``create_app`` and ``AppSettings`` load on first use, so registering ``lightnet serve coordinator``
(``serve.register``) costs the ``lightnet`` command no FastAPI import.
"""

from __future__ import annotations

__all__ = ["AppSettings", "create_app"]


def __getattr__(name: str):
    if name == "create_app":
        from .app import create_app
        return create_app
    if name == "AppSettings":
        from .settings import AppSettings
        return AppSettings
    raise AttributeError(name)
