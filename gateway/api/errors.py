"""The one place where the service's refusals become HTTP status codes.

Routers call the service and let its exceptions (`pcc.gateway.service.errors`) propagate; each is
answered here as `{"detail": message}` with its status. Request bodies that fail validation are
answered here too, without echoing the input back.
"""

from __future__ import annotations

from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

from pcc.gateway.service.errors import (
    Conflict,
    InvalidRequest,
    NotFound,
    NotReady,
    ServiceError,
    StorageUnavailable,
)

STATUS_OF: dict[type[ServiceError], int] = {
    InvalidRequest: 422,
    NotFound: 404,
    Conflict: 409,
    NotReady: 503,
    StorageUnavailable: 503,
}


def status_of(exc: ServiceError) -> int:
    for cls in type(exc).__mro__:
        if cls in STATUS_OF:
            return STATUS_OF[cls]
    return 500


async def _service_error(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, ServiceError)
    return JSONResponse({"detail": str(exc)}, status_code=status_of(exc))


async def _validation_error(request: Request, exc: Exception) -> JSONResponse:
    """422 with each error's location and message. The offending input is left out: it may hold
    NaN or bytes that JSON cannot carry (FastAPI's default handler would fail with a 500)."""
    assert isinstance(exc, RequestValidationError)
    errors = [{"loc": list(e.get("loc", ())), "msg": str(e.get("msg", "")), "type": str(e.get("type", ""))}
              for e in exc.errors()]
    return JSONResponse({"detail": jsonable_encoder(errors)}, status_code=422)


def install_error_handlers(app: FastAPI) -> None:
    app.add_exception_handler(ServiceError, _service_error)
    app.add_exception_handler(RequestValidationError, _validation_error)
