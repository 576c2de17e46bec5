"""The API's one router: every resource's routes, in the order the OpenAPI document lists
them (a job's impact statistics, jobs, studies, engines/me/health/metrics, packings).
impacts comes before jobs: routes match in the order they were added, and jobs'
/plots/{name}.png would take plots/impacts.png for a series name."""
from __future__ import annotations

from fastapi import APIRouter

from .routes import calibrations, impacts, jobs, misc, packings, studies

api_router = APIRouter()
api_router.include_router(impacts.router)
api_router.include_router(jobs.router)
api_router.include_router(studies.router)
api_router.include_router(calibrations.router)
api_router.include_router(misc.router)
api_router.include_router(packings.router)
