"""The API's one router: every resource's routes, in the order the OpenAPI document lists
them (jobs, studies, engines/me/health/metrics, packings)."""
from __future__ import annotations

from fastapi import APIRouter

from .routes import jobs, misc, packings, studies

api_router = APIRouter()
api_router.include_router(jobs.router)
api_router.include_router(studies.router)
api_router.include_router(misc.router)
api_router.include_router(packings.router)
