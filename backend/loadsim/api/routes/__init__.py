"""The API's routers, one per resource, gathered under /api/v1."""

from fastapi import APIRouter

from loadsim.api import stream
from loadsim.api.routes import analysis, auth, bench, plans, profiles, runs, users

router = APIRouter()
for module in (auth, bench, profiles, runs, analysis, plans, users, stream):
    router.include_router(module.router)
