"""The API's routers, one per resource, gathered under /api/v1."""

from fastapi import APIRouter

from loadsim.api import stream
from loadsim.api.routes import analysis, auth, bench, campaigns, catalog, drives, exports, jobs, plans, profiles, runs, users

#: The modules whose routers make up the API.
MODULES = (auth, bench, profiles, runs, exports, analysis, plans, users, catalog, jobs, campaigns, drives, stream)
router = APIRouter()
for module in MODULES:
    router.include_router(module.router)
