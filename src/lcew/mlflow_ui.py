"""The MLflow UI as ``make ui`` serves it (``mlflow ui --app-name lcew``): MLflow's own app,
opening on the "Model training" view.

MLflow 3.18's UI picks an experiment's view from a sidebar switch kept in the browser's local
storage (``mlflow.workflowType_v1``), defaulting to "GenAI apps & agents" — a traces page — on a
browser that has not chosen; the ``mlflow.experimentKind`` tag no longer decides it. This app adds
one line to the UI's page that sets the switch to model training when the browser has no choice
yet, so a user's own choice is kept. Everything else is MLflow's app unchanged.
"""

from __future__ import annotations

from flask import Response, request
from mlflow.server import app as flask_app
from mlflow.server.fastapi_app import app  # noqa: F401  (the ASGI app uvicorn serves; wraps flask_app)

WORKFLOW_KEY = "mlflow.workflowType_v1"  # key and JSON value as the UI's useLocalStorage writes them
DEFAULT_WORKFLOW = "machine_learning"
_SCRIPT = (
    f"<script>try{{if(!localStorage.getItem('{WORKFLOW_KEY}'))"
    f"localStorage.setItem('{WORKFLOW_KEY}','\"{DEFAULT_WORKFLOW}\"')}}catch(e){{}}</script>"
).encode()


@flask_app.after_request
def _open_on_model_training(response: Response) -> Response:
    if request.method != "GET" or response.mimetype != "text/html" or response.status_code != 200:
        return response
    response.direct_passthrough = False
    body = response.get_data()
    if b"<head>" in body and _SCRIPT not in body:
        response.set_data(body.replace(b"<head>", b"<head>" + _SCRIPT, 1))
    return response
