"""Which model serves: the first one at start, hot swaps, the registry in the database.

A model is loaded, checked against the mesh and warmed up off the event loop; only then is it
recorded as active and swapped in between two epochs, together with its transform. Any failure
before the swap leaves the serving model and transform as they were.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path

from sqlalchemy.exc import SQLAlchemyError

from pcc.gateway.contract import MeshSpec
from pcc.gateway.service.errors import InvalidRequest, StorageUnavailable
from pcc.gateway.service.pipeline.calibrator import Calibrator
from pcc.gateway.service.pipeline.inference import LoadedModel, ModelError, load_model
from pcc.gateway.service.pipeline.positions import Transform
from pcc.gateway.service.store import Store

REPO_ROOT = Path(__file__).resolve().parents[3]
SHIPPED_MODEL_DIR = REPO_ROOT / "models" / "pretrained"


def find_default_model() -> Path | None:
    """The shipped model, when `models/pretrained/` holds one (directly or in one sub-folder)."""
    if (SHIPPED_MODEL_DIR / "model.json").is_file():
        return SHIPPED_MODEL_DIR
    for candidate in sorted(SHIPPED_MODEL_DIR.glob("*/model.json")):
        return candidate.parent
    return None


SwapIn = Callable[[LoadedModel, Transform | None], None]


class ModelManager:
    """`swap_in(model, transform)` is the gateway's: it changes both between two epochs."""

    def __init__(self, *, mesh: MeshSpec, store: Store, calibrator: Calibrator, threads: int,
                 model_dir: str | Path | None, swap_in: SwapIn) -> None:
        self.mesh = mesh
        self.store = store
        self.calibrator = calibrator
        self.threads = threads
        self.model_dir = model_dir
        self._swap_in = swap_in
        self._lock = asyncio.Lock()
        self.current: LoadedModel | None = None
        self.swaps = 0
        self.refusals = 0

    def initial_path(self) -> Path:
        """--model, else the model active in the database, else the shipped one."""
        if self.model_dir is not None:
            return Path(self.model_dir)
        active = self.store.active_model()
        if active is not None and Path(active.path).is_dir():
            return Path(active.path)
        shipped = find_default_model()
        if shipped is not None:
            return shipped
        raise ModelError(
            f"no model to serve: pass --model DIR (a folder with model.onnx and model.json); "
            f"none is active in the database and {SHIPPED_MODEL_DIR} holds no shipped model yet"
        )

    async def load_initial(self) -> LoadedModel:
        """At start: a failure is raised as it is (a ModelError names the problem)."""
        path = await asyncio.to_thread(self.initial_path)
        model = await asyncio.to_thread(load_model, path, self.mesh, threads=self.threads)
        transform = await self._activate(model)
        self._install(model, transform)
        return model

    async def swap(self, path: str | Path) -> LoadedModel:
        """Load, check and warm up another model; serve it from the next epoch. A bad one raises
        InvalidRequest and the current model keeps serving."""
        async with self._lock:
            try:
                model = await asyncio.to_thread(load_model, Path(path), self.mesh, threads=self.threads)
            except ModelError as exc:
                self.refusals += 1
                raise InvalidRequest(f"model refused, the current one keeps serving: {exc}") from exc
            try:
                transform = await self._activate(model)
            except SQLAlchemyError as exc:
                self.refusals += 1
                raise StorageUnavailable.because("the current model keeps serving", exc) from exc
            self._install(model, transform)
            self.swaps += 1
            return model

    async def registry(self) -> list[dict]:
        try:
            records = await asyncio.to_thread(self.store.models)
        except SQLAlchemyError as exc:
            raise StorageUnavailable.because("", exc) from exc
        return [asdict(m) for m in records]

    async def _activate(self, model: LoadedModel) -> Transform | None:
        """Record `model` as active and pick its transform (database work, off the loop)."""
        meta = model.describe() | {"model_json": model.info.model_dump(mode="json", exclude={"preprocessing"})}
        await asyncio.to_thread(self.store.register_model, sha256=model.sha256, path=str(model.path.resolve()),
                                meta=meta, activate=True)
        return await asyncio.to_thread(self.calibrator.transform_for, model)

    def _install(self, model: LoadedModel, transform: Transform | None) -> None:
        self._swap_in(model, transform)
        self.current = model
