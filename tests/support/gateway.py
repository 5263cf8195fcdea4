"""Real pieces for the gateway tests: a small ONNX model made with onnx.helper, a live uvicorn
server on an ephemeral loopback port, and epochs whose chart position is known by construction."""

from __future__ import annotations

import asyncio
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import onnx
import uvicorn
from onnx import TensorProto, helper, numpy_helper

from pcc.gateway.acquisition.settings import DEFAULT_LINKS
from pcc.gateway.contract import Epoch, MeshSpec
from pcc.gateway.service.events import Position, PositionEvent
from pcc.runtime.model_dir import IoInfo, ModelInfo, PreprocessingInfo, TransformInfo, save_model_info

TAPS = 90
FIRST_PATH_TAP = 5
SCALE = 1000.0
# The fixture model reads u from link 0, tap 20 and v from link 1, tap 20: chart = 10 * |cir| / SCALE.
U_LINK, V_LINK, PROBE_TAP, GAIN = 0, 1, 20, 10.0

MESH = MeshSpec(links=DEFAULT_LINKS, window_taps=TAPS, first_path_tap=FIRST_PATH_TAP, rate_hz=40.0,
                nodes=tuple({"id": i, "role": "transceiver" if i < 4 else "receiver", "x": float(x), "y": float(y), "z": 1.5}
                            for i, (x, y) in enumerate([(0, 0), (6, 0), (6, 5), (0, 5), (3, 0), (3, 5)])))


def make_model_dir(path: Path, *, links=DEFAULT_LINKS, first_path_tap: int = FIRST_PATH_TAP, bias=(0.0, 0.0),
                   transform: list[list[float]] | None = None, hidden: int = 0, dense_seed: int | None = None) -> Path:
    """A linear (or, with `hidden`, a two-layer) chart model in the real model-directory format.

    With `dense_seed` every tap of every link weighs in (random weights): a position then depends
    on all of an epoch's CIRs, as the firmware comparison (tests/firmware/) needs."""
    path.mkdir(parents=True, exist_ok=True)
    n_links = len(links)
    w = np.zeros((n_links * TAPS, 2), np.float32)
    w[U_LINK * TAPS + PROBE_TAP, 0] = GAIN
    w[V_LINK * TAPS + PROBE_TAP, 1] = GAIN
    if dense_seed is not None:
        w = np.random.default_rng(dense_seed).normal(0.0, 0.05, w.shape).astype(np.float32)
    nodes = [helper.make_node("Reshape", ["cir", "shape"], ["flat"])]
    inits = [numpy_helper.from_array(np.array([-1, n_links * TAPS], np.int64), "shape")]
    if hidden:
        # an identity-preserving hidden layer: relu(x W1) W2 with W1 = [w, -w, noise], W2 picks +/-,
        # so the output is the same but the graph costs a realistic amount of compute
        rng = np.random.default_rng(0)
        w1 = np.concatenate([w, -w, rng.normal(0, 1e-3, (n_links * TAPS, hidden)).astype(np.float32)], axis=1)
        w2 = np.zeros((hidden + 4, 2), np.float32)
        w2[0, 0], w2[1, 1], w2[2, 0], w2[3, 1] = 1, 1, -1, -1
        inits += [numpy_helper.from_array(w1, "w1"), numpy_helper.from_array(w2, "w2")]
        nodes += [helper.make_node("MatMul", ["flat", "w1"], ["h"]), helper.make_node("Relu", ["h"], ["hr"]),
                  helper.make_node("MatMul", ["hr", "w2"], ["lin"])]
    else:
        inits.append(numpy_helper.from_array(w, "w"))
        nodes.append(helper.make_node("MatMul", ["flat", "w"], ["lin"]))
    inits.append(numpy_helper.from_array(np.asarray(bias, np.float32), "b"))
    nodes.append(helper.make_node("Add", ["lin", "b"], ["chart"]))
    graph = helper.make_graph(
        nodes, "fixture",
        [helper.make_tensor_value_info("cir", TensorProto.FLOAT, ["N", n_links, TAPS])],
        [helper.make_tensor_value_info("chart", TensorProto.FLOAT, ["N", 2])],
        inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    onnx.checker.check_model(model)
    onnx.save(model, str(path / "model.onnx"))
    info = ModelInfo(
        links=list(links), window_taps=TAPS, first_path_tap=first_path_tap, rate_hz=40.0,
        preprocessing=PreprocessingInfo(scale=SCALE, fill_profile=[[0.05] * TAPS for _ in links]),
        io=IoInfo(input_shape=[None, n_links, TAPS]),
        transform=None if transform is None else TransformInfo(kind="affine", matrix=transform, rmse_m=0.0, n_points=20),
    )
    save_model_info(path, info)
    return path


def epoch_at(seq: int, u: float, v: float, *, t: float | None = None, n_links: int = 14,
             mask: np.ndarray | None = None, rng: np.random.Generator | None = None) -> Epoch:
    """An epoch that the fixture model maps to chart (u, v) (0 <= u, v <= GAIN)."""
    rng = rng or np.random.default_rng(seq)
    cir = (rng.normal(0, 5, (n_links, TAPS)) + 1j * rng.normal(0, 5, (n_links, TAPS))).astype(np.complex64)
    phase = np.exp(1j * rng.uniform(0, 2 * np.pi, 2))
    cir[U_LINK, PROBE_TAP] = SCALE * u / GAIN * phase[0]
    cir[V_LINK, PROBE_TAP] = SCALE * v / GAIN * phase[1]
    now = time.monotonic()
    mask = np.ones(n_links, bool) if mask is None else mask
    return Epoch(seq=seq, t=time.time() if t is None else t, cir=cir, link_mask=mask, usable_mask=mask,
                 age_frames=np.zeros(n_links, np.uint16), degraded=False, diag={},
                 t_last_report_monotonic=now, t_emit_monotonic=now)


def position_event(seq: int, t: float, *, x: float | None = 1.0, y: float | None = 2.0, zones=(),
                   present: bool = True, quality: float = 0.9, people: int | None = None) -> PositionEvent:
    """A position event as the pipeline publishes it (calibrated; no coordinates when `x` is None;
    `zones` None: unknown, as with two or more people)."""
    position = Position(seq=seq, t=t, x=x, y=None if x is None else y, u=0.1, v=0.2, calibrated=True, n_links=14,
                        quality=quality, degraded=False, latency_ms=1.0, t_report_mono=time.monotonic(),
                        t_emit_mono=time.monotonic(), present=present, people=people)
    return PositionEvent(position, None if zones is None else tuple(zones))


@dataclass
class LiveServer:
    """uvicorn serving an app in a thread on the settings' host (127.0.0.1 unless a test asks for
    0.0.0.0), an ephemeral port, TLS when the settings name a certificate; clients use 127.0.0.1."""

    app: object
    port: int = 0
    server: uvicorn.Server | None = None
    thread: threading.Thread | None = None

    @property
    def _tls(self) -> bool:
        return self.app.state.settings.ssl_certfile is not None

    @property
    def url(self) -> str:
        return f"{'https' if self._tls else 'http'}://127.0.0.1:{self.port}"

    @property
    def ws_url(self) -> str:
        return f"{'wss' if self._tls else 'ws'}://127.0.0.1:{self.port}/ws"

    @property
    def gateway(self):
        return self.app.state.gateway

    def start(self, timeout_s: float = 30.0) -> LiveServer:
        settings = self.app.state.settings
        from pcc.gateway.api.app import listen_socket
        from pcc.gateway.api.server import server_config

        # the gateway's own server configuration (its limits), as `pcc serve` runs it
        config = server_config(self.app, settings, host=settings.host, port=0, lifespan="on",
                               timeout_graceful_shutdown=2)
        self.server = uvicorn.Server(config)

        sock = listen_socket(settings.host, self.port, send_buffer_bytes=settings.send_buffer_bytes)
        self.thread = threading.Thread(target=self.server.run, kwargs={"sockets": [sock]}, daemon=True)
        self.thread.start()
        deadline = time.monotonic() + timeout_s
        while not self.server.started:
            if not self.thread.is_alive() or time.monotonic() > deadline:
                raise RuntimeError("uvicorn did not start")
            time.sleep(0.02)
        self.port = self.server.servers[0].sockets[0].getsockname()[1]
        return self

    def stop(self) -> None:
        if self.server is not None:
            self.server.should_exit = True
        if self.thread is not None:
            self.thread.join(15)

    def feed(self, epoch) -> None:
        """Hand an epoch to the gateway as the acquisition would (thread-safe)."""
        self.gateway.on_epoch(epoch)

    def call(self, coro_fn, timeout_s: float = 10.0):
        """Run a coroutine function on the server's event loop and wait for its result."""
        loop = self.gateway._loop
        return asyncio.run_coroutine_threadsafe(coro_fn(), loop).result(timeout_s)


def wait_until(predicate, timeout_s: float = 5.0, interval_s: float = 0.01) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(interval_s)
    return predicate()
