"""The HTTP response of a run's export: streamed, with a ``run-<id>.<format>`` file name."""

from __future__ import annotations

from fastapi.responses import StreamingResponse
from sqlalchemy.orm import Session

from loadsim.exports import FORMATS, MEDIA_TYPES, export_stream
from loadsim.storage.models import Run

__all__ = ["FORMATS", "export_response", "file_responses"]


def file_responses(*formats: str) -> dict:
    """The ``responses`` of an endpoint streaming a run as one of ``formats``: their media types, for the OpenAPI schema."""
    content = {MEDIA_TYPES[fmt]: {"schema": {"type": "string", "format": "binary"}} for fmt in formats}
    return {200: {"description": f"the run's samples as {' or '.join(formats)}, as an attachment", "content": content}}


def export_response(session: Session, run: Run, fmt: str) -> StreamingResponse:
    """Stream ``run`` as ``fmt`` (a key of :data:`loadsim.exports.MEDIA_TYPES`), read with sessions of its own."""
    headers = {"Content-Disposition": f'attachment; filename="run-{run.id}.{fmt}"'}
    return StreamingResponse(export_stream(session.get_bind(), run, fmt), media_type=MEDIA_TYPES[fmt], headers=headers)
