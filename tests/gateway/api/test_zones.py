"""Zones through the HTTP API of a live gateway (real uvicorn, real SQLite, the fixture model with an
identity chart -> metres transform and each superframe's own position served, not the mean of the
last three, so a fed epoch's chart position is its position in metres)."""

from __future__ import annotations

import contextlib
import json
import threading
import time

import httpx
import pytest
from prometheus_client.parser import text_string_to_metric_families
from sqlalchemy import create_engine, inspect
from websockets.sync.client import connect

from pcc.gateway.service.store import Store, migrate
from tests.support.gateway import epoch_at, make_model_dir, wait_until

TOKEN = "z0nes"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
DESK = {"name": "desk", "polygon": [[1, 1], [3, 1], [3, 3], [1, 3]], "margin_m": 0.0, "dwell_s": 0.2}


@pytest.fixture
def server(make_server, tmp_path):
    model = make_model_dir(tmp_path / "identity", transform=[[1, 0, 0], [0, 1, 0]])
    return make_server(model, api_token=TOKEN, position_average_frames=1)


def _zone_rows(server) -> list[dict]:
    return server.gateway.store.zones()


def test_zone_crud_and_refusals_store_nothing(server):
    base = server.url
    assert httpx.post(base + "/zones", json=DESK).status_code == 401
    assert httpx.post(base + "/zones", json=DESK, headers={"Authorization": "Bearer wrong"}).status_code == 401
    assert _zone_rows(server) == []
    r = httpx.post(base + "/zones", json=DESK, headers=AUTH)
    assert r.status_code == 201, r.text
    desk = r.json()
    assert desk["name"] == "desk" and desk["polygon"] == DESK["polygon"] and desk["occupied"] is False
    refusals = [
        ({**DESK, "name": " DESK "}, "exists already"),
        ({"name": "bow", "polygon": [[1, 1], [3, 3], [3, 1], [1, 3]]}, "self-intersecting polygon"),
        ({"name": "line", "polygon": [[1, 1], [2, 2], [3, 3]]}, "degenerate polygon"),
        ({"name": "out", "polygon": [[5, 4], [9, 4], [9, 5], [5, 5]]}, "outside the room"),
        ({"name": "thin", "polygon": [[1, 1], [1.2, 1], [1.2, 3], [1, 3]], "margin_m": 0.2}, "narrower than twice"),
        ({"name": "", "polygon": DESK["polygon"]}, "non-empty name"),
    ]
    for body, needle in refusals:
        r = httpx.post(base + "/zones", json=body, headers=AUTH)
        assert r.status_code == 422 and needle in r.json()["detail"], (body, r.text)
    nan = '{"name": "nan", "polygon": [[1, 1], [NaN, 1], [2, 2]]}'
    r = httpx.post(base + "/zones", content=nan, headers=AUTH | {"content-type": "application/json"})
    assert r.status_code == 422 and "finite" in json.dumps(r.json()["detail"])
    assert [z["name"] for z in _zone_rows(server)] == ["desk"]

    sofa = httpx.post(base + "/zones", json={"name": "sofa", "polygon": [[4, 1], [6, 1], [6, 3], [4, 3]]},
                      headers=AUTH).json()
    assert (sofa["margin_m"], sofa["dwell_s"]) == (0.2, 1.0)  # the settings' defaults
    r = httpx.put(f"{base}/zones/{sofa['id']}", json={**DESK, "name": "desk"}, headers=AUTH)
    assert r.status_code == 422 and "exists already" in r.json()["detail"]
    r = httpx.put(f"{base}/zones/{sofa['id']}", json={"name": "couch", "polygon": [[4, 1], [6.5, 1], [6.5, 3], [4, 3]]},
                  headers=AUTH)
    assert r.status_code == 200 and r.json()["name"] == "couch" and r.json()["margin_m"] == 0.2
    assert httpx.put(f"{base}/zones/999", json=DESK, headers=AUTH).status_code == 404
    assert httpx.delete(f"{base}/zones/{sofa['id']}").status_code == 401
    assert httpx.delete(f"{base}/zones/{sofa['id']}", headers=AUTH).status_code == 204
    assert httpx.delete(f"{base}/zones/{sofa['id']}", headers=AUTH).status_code == 404
    assert httpx.get(f"{base}/zones/{sofa['id']}/events").status_code == 404
    assert [z["name"] for z in httpx.get(base + "/zones").json()] == ["desk"]
    assert [z["name"] for z in _zone_rows(server)] == ["desk"]


def _ws_collect(url: str, out: list, ready: threading.Event, stop: threading.Event) -> None:
    with connect(url, open_timeout=10) as ws:
        ready.set()
        while not stop.is_set():
            try:
                out.append(json.loads(ws.recv(timeout=0.2)))
            except TimeoutError:
                continue


def test_enter_exit_on_ws_sse_database_and_occupancy(server):
    base = server.url
    zone = httpx.post(base + "/zones", json=DESK, headers=AUTH).json()
    ws_messages: list[dict] = []
    ready, stop = threading.Event(), threading.Event()
    reader = threading.Thread(target=_ws_collect, args=(server.ws_url, ws_messages, ready, stop), daemon=True)
    reader.start()
    assert ready.wait(10)
    sse_lines: list[str] = []

    def sse() -> None:
        with contextlib.suppress(httpx.HTTPError), httpx.Client(timeout=10) as c, \
                c.stream("GET", base + "/position", headers={"Accept": "text/event-stream"}) as r:
            for line in r.iter_lines():
                sse_lines.append(line)
                if sum('"type":"zone"' in x for x in sse_lines) >= 2:
                    return

    sse_thread = threading.Thread(target=sse, daemon=True)
    sse_thread.start()
    time.sleep(0.5)
    t0 = time.time()
    path = [(5.0, 2.0)] * 8 + [(2.0, 2.0)] * 20 + [(5.0, 2.0)] * 20  # out, in for 0.5 s, out for 0.5 s
    for i, (x, y) in enumerate(path, start=1):
        server.feed(epoch_at(i, x, y, t=t0 + i * 0.025))
        wait_until(lambda n=i: server.gateway.latest and server.gateway.latest.position.seq == n, 2.0)
    assert wait_until(lambda: sum(m.get("type") == "zone" for m in ws_messages) >= 2, 5)
    stop.set()
    reader.join(5)
    events = [m for m in ws_messages if m.get("type") == "zone"]
    assert [(e["zone"], e["name"], e["event"]) for e in events] == [(zone["id"], "desk", "enter"), (zone["id"], "desk", "exit")]
    # enter: the 9th position is the first inside, the dwell of 0.2 s is complete 8 frames later
    assert events[0]["t"] == pytest.approx(t0 + 17 * 0.025) and events[1]["t"] == pytest.approx(t0 + 37 * 0.025)
    positions = {m["seq"]: m for m in ws_messages if m.get("type") == "position"}
    assert positions[16]["zones"] == [] and positions[17]["zones"] == [zone["id"]] and positions[37]["zones"] == []
    assert wait_until(lambda: sum('"type":"zone"' in line for line in sse_lines) >= 2, 5)

    stored = httpx.get(f"{base}/zones/{zone['id']}/events", params={"start": t0, "end": t0 + 10}).json()
    assert [(e["event"], e["t"]) for e in stored] == [(e["event"], e["t"]) for e in events]
    assert httpx.get(f"{base}/zones/{zone['id']}/events", params={"start": t0 + 0.6}).json() == stored[1:]
    assert httpx.get(f"{base}/zones/{zone['id']}/events", params={"start": 10, "end": 5}).status_code == 422
    occ = httpx.get(base + "/occupancy").json()
    assert (occ["present"], occ["zones"]) == (True, {str(zone["id"]): False})
    assert occ["t"] == pytest.approx(t0 + len(path) * 0.025)
    assert occ["people"] is None and occ["people_score"] is None  # the fixture model is not counted
    # two or more people (the pipeline holds the tracker): every zone's occupancy is unknown
    server.gateway.zone_tracker.update(t0 + 2.0, None, held=True)
    assert httpx.get(base + "/occupancy").json()["zones"] == {str(zone["id"]): None}
    assert httpx.get(base + "/zones").json()[0]["occupied"] is None
    server.gateway.zone_tracker.update(t0 + 2.025, None)
    assert httpx.get(base + "/occupancy").json()["zones"] == {str(zone["id"]): False}

    metrics = {f.name: f for f in text_string_to_metric_families(httpx.get(base + "/metrics").text)}
    assert {s.labels["event"]: s.value for s in metrics["pcc_zone_events"].samples} == {"enter": 1.0, "exit": 1.0}
    assert metrics["pcc_pipeline_latency_seconds"].type == "histogram"
    assert metrics["pcc_inference_duration_seconds"].type == "histogram"
    for family in metrics.values():
        assert not family.name.endswith("_ms"), family.name
        for sample in family.samples:
            assert not {"person", "zone", "name"} & set(sample.labels), sample
            if family.type == "counter" and not sample.name.endswith("_created"):
                assert sample.name.endswith("_total"), sample.name


def test_zones_survive_a_restart(make_server, tmp_path):
    model = make_model_dir(tmp_path / "identity", transform=[[1, 0, 0], [0, 1, 0]])
    db = f"sqlite:///{tmp_path / 'zones.db'}"
    first = make_server(model, db=db, api_token=TOKEN)
    assert httpx.post(first.url + "/zones", json=DESK, headers=AUTH).status_code == 201
    first.stop()
    second = make_server(model, db=db, api_token=TOKEN)
    assert [z["name"] for z in httpx.get(second.url + "/zones").json()] == ["desk"]


def _tables(url: str) -> set[str]:
    engine = create_engine(url)
    try:
        return set(inspect(engine).get_table_names())
    finally:
        engine.dispose()


def check_zone_migration(url: str) -> None:
    migrate(url)
    store = Store(url, run_migrations=False)
    zone = store.add_zone(name="desk", polygon=[[0, 0], [1, 0], [1, 1]], margin_m=0.2, dwell_s=1.0)
    other = store.add_zone(name="sofa", polygon=[[2, 0], [3, 0], [3, 1]], margin_m=0.2, dwell_s=1.0)
    store.log_zone_events([{"zone_id": zone["id"], "name": "desk", "event": "enter", "t": 10.0},
                           {"zone_id": zone["id"], "name": "desk", "event": "exit", "t": 12.0},
                           {"zone_id": other["id"], "name": "sofa", "event": "enter", "t": 11.0}])
    assert [e["event"] for e in store.zone_events(zone["id"], 9.0, 11.0)] == ["enter"]
    assert store.delete_zone(zone["id"]) and store.zone_events(zone["id"]) == []
    assert len(store.zone_events(other["id"])) == 1
    store.close()
    migrate(url, "0002", downgrade=True)
    assert {"zones", "zone_events"}.isdisjoint(_tables(url)) and {"positions", "calibrations"} <= _tables(url)
    migrate(url)
    assert {"zones", "zone_events"} <= _tables(url)
    store = Store(url)
    assert store.zones() == []  # dropped with its table
    store.close()


def test_zone_migration_upgrade_downgrade_sqlite(sqlite_url):
    check_zone_migration(sqlite_url)


@pytest.mark.postgres
def test_zone_migration_upgrade_downgrade_postgres(postgres_url):
    try:
        check_zone_migration(postgres_url)
    finally:
        migrate(postgres_url, "base", downgrade=True)
