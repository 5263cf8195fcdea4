"""Prometheus collector reading the gateway's counters at scrape time.

Names follow Prometheus conventions: base units in the name (`_seconds`), counters exposed with
`_total` (prometheus-client appends it to a CounterMetricFamily), latencies as histograms (observed
per superframe in `pcc.gateway.service.pipeline.latency`), no per-person or per-zone labels.
"""

from __future__ import annotations

from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily
from prometheus_client.registry import Collector


class GatewayCollector(Collector):
    def __init__(self, app) -> None:
        self.app = app

    def collect(self):
        gateway = getattr(self.app.state, "gateway", None)
        if gateway is None:
            return
        try:
            h = gateway.health()  # the same snapshot as GET /health: the parts' own figures, read once
        except Exception:  # a health snapshot failing must not break the scrape
            return

        def counter(name, doc, value):
            c = CounterMetricFamily(name, doc)
            c.add_metric([], float(value))
            return c

        def gauge(name, doc, value):
            g = GaugeMetricFamily(name, doc)
            g.add_metric([], float("nan") if value is None else float(value))
            return g

        yield counter("pcc_positions_published", "positions published to clients", h.positions.published)
        yield gauge("pcc_position_rate_hz", "positions per second over the last 2 s", h.positions.rate_hz)
        yield counter("pcc_epochs_submitted", "epochs handed to inference", h.inference.submitted)
        yield counter("pcc_epochs_skipped", "epochs replaced while pending: inference fell behind", h.inference.skipped)
        yield counter("pcc_inference_errors", "epochs whose inference raised", h.inference.errors)
        yield from gateway.latency.collect()
        yield gauge("pcc_clients", "WebSocket and SSE subscribers", h.clients.subscribers)
        yield counter("pcc_client_messages_dropped", "messages dropped for slow clients", h.clients.dropped_messages)
        yield counter("pcc_position_log_rows_written", "position log rows written", h.position_log.written)
        yield counter("pcc_position_log_errors", "failed position log writes", h.position_log.errors)
        access = getattr(self.app.state, "access", None)
        if access is not None:
            yield counter("pcc_auth_failures", "requests with a wrong token", access.attempts.total)
            yield counter("pcc_auth_rate_limited", "requests refused (429) after too many wrong tokens",
                          access.attempts.rejected_total)
            yield counter("pcc_auth_rate_limited_global", "of those, refused by the global budget (all addresses)",
                          access.attempts.rejected_global)
        yield from refusal_metrics(self.app.state.refusals.health())
        if gateway.models is not None:
            yield counter("pcc_model_swaps", "models hot-swapped in", gateway.models.swaps)
            yield counter("pcc_model_refusals", "models refused at load", gateway.models.refusals)
        yield gauge("pcc_calibrated", "1 when a chart -> metres transform is in use", h.calibration is not None)
        yield gauge("pcc_zones", "zones defined", h.zones.count)
        yield gauge("pcc_zones_occupied", "zones occupied now", len(h.zones.occupied))
        events = CounterMetricFamily("pcc_zone_events", "zone enter and exit events", labels=["event"])
        for kind in ("enter", "exit"):
            events.add_metric([kind], float(h.zones.events.get(kind, 0)))
        yield events
        if h.mqtt is not None:
            yield gauge("pcc_mqtt_connected", "1 while connected to the MQTT broker", h.mqtt.connected)
            yield counter("pcc_mqtt_connects", "successful connections to the broker", h.mqtt.connects)
            yield counter("pcc_mqtt_connection_errors", "failed or lost broker connections", h.mqtt.connection_errors)
            yield counter("pcc_mqtt_messages_published", "messages handed to the broker", h.mqtt.messages_published)
            dropped = CounterMetricFamily("pcc_mqtt_messages_dropped", "messages that never reached the broker: "
                                          "bus (publisher behind), disconnected (positions while away), buffer (full)",
                                          labels=["reason"])
            for reason, value in h.mqtt.dropped.items():
                dropped.add_metric([reason], float(value))
            yield dropped
        if h.superframe is not None:
            yield gauge("pcc_superframe_rate_hz", "epochs released per second", h.superframe.rate_hz)
            yield counter("pcc_superframes_degraded", "degraded epochs", h.superframe.degraded)
            yield counter("pcc_reports", "CIR reports received", h.superframe.reports)


def refusal_metrics(r):
    """`RefusalsHealth` as counters: connections, subscribers by kind, requests by reason."""
    c = CounterMetricFamily("pcc_connections_refused", "connections answered 503 at once: max_connections were open")
    c.add_metric([], float(r.connections))
    yield c
    c = CounterMetricFamily("pcc_connections_idle_closed", "connections closed for sending nothing within request_timeout_s")
    c.add_metric([], float(r.idle_closed))
    yield c
    subs = CounterMetricFamily("pcc_subscribers_refused", "stream clients past ws_max_clients / sse_max_clients",
                               labels=["kind"])
    for kind, value in r.subscribers.items():
        subs.add_metric([kind], float(value))
    yield subs
    reqs = CounterMetricFamily("pcc_requests_rejected", "requests refused before a route, by reason "
                               "(docs/security.md)", labels=["reason"])
    for reason, value in r.requests.items():
        reqs.add_metric([reason], float(value))
    yield reqs
