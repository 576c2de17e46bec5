"""The REST API, laid out as the FastAPI full-stack template's backend (app/api): main.py
assembles the routers of routes/ (one module per resource), deps.py holds the typed
dependencies they take (the service context, settings, a database session, the current
user), admission.py what a submission must pass before its jobs are stored."""
