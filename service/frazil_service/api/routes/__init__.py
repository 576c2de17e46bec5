"""One module per resource of /v1: jobs, studies, packings; misc holds /v1/engines,
/v1/me, /healthz and /metrics."""
