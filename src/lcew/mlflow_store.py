"""Artifact locations relative to the store, so that ``mlruns/`` can be copied or moved.

MLflow records every artifact location as a full URI; with ``file://`` those name the folder the
store was written in, and a moved store shows no artifacts. The project's experiments therefore
use ``lcew-store:/artifacts/<experiment>``: a path *inside the store*, resolved against the folder
of the sqlite database MLflow is pointed at — the client's tracking URI, or the tracking server's
backend store (``mlflow ui --backend-store-uri``). The scheme is registered through MLflow's
``mlflow.artifact_repository`` entry point (``pyproject.toml``), so the UI and ``models:/`` URIs
use it like any built-in store. (The server's ``mlflow-artifacts:`` proxy would need a running
server while the pipeline logs; this needs none.)
"""

from __future__ import annotations

import os
from pathlib import Path
from urllib.parse import urlparse

from mlflow.store.artifact.local_artifact_repo import LocalArtifactRepository

SCHEME = "lcew-store"
#: set by ``mlflow server`` / ``mlflow ui`` for its workers: the backend store they serve
SERVER_STORE_ENV = "_MLFLOW_SERVER_FILE_STORE"


def store_uri(relative: str) -> str:
    """The location of ``relative`` (a path inside the store folder) as a movable URI."""
    return f"{SCHEME}:/{relative.strip('/')}"


def _sqlite_folder(uri: str | None) -> Path | None:
    if not uri or not uri.startswith("sqlite:///"):
        return None
    return Path(uri[len("sqlite:///") :]).parent


def store_folder(tracking_uri: str | None = None) -> Path:
    """The store folder an ``lcew-store:`` URI is relative to: the tracking server's backend
    store inside a server, else the client's tracking URI."""
    import mlflow

    for uri in (os.environ.get(SERVER_STORE_ENV), tracking_uri, mlflow.get_tracking_uri()):
        folder = _sqlite_folder(uri)
        if folder is not None:
            return folder.resolve()
    raise ValueError(
        f"{SCHEME}: locations are relative to a sqlite store; "
        f"the tracking URI is {mlflow.get_tracking_uri()!r}"
    )


class StoreArtifactRepository(LocalArtifactRepository):
    """A local artifact folder addressed relative to the store (``lcew-store:/artifacts/…``)."""

    def __init__(self, artifact_uri: str, tracking_uri: str | None = None, registry_uri: str | None = None):
        relative = urlparse(artifact_uri).path.lstrip("/")
        if ".." in Path(relative).parts:
            raise ValueError(f"{artifact_uri!r} leaves the store")
        local = (store_folder(tracking_uri) / relative).as_uri()
        super().__init__(local, tracking_uri=tracking_uri, registry_uri=registry_uri)
        self.artifact_uri = artifact_uri  # what MLflow joins sub-paths onto stays movable
