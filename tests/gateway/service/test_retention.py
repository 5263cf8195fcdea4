"""The position log's retention rule (gateway/service/store/retention.py) on a real SQLite file and PostgreSQL."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pcc.gateway.service.store import Store
from pcc.gateway.service.store.retention import RetentionRule

RULE = RetentionRule(full_rate_s=100.0, downsample_s=1.0, retention_s=500.0, prune_every_s=20.0)
RATE_HZ = 10.0


def test_plan_thins_whole_buckets_once_and_deletes_beyond_retention():
    rule = RetentionRule()  # 1 h full rate, 1 s buckets, 1 day
    first = rule.plan(newest_t=100_000.5, thinned_until_t=-math.inf)
    assert first.delete_before_t == pytest.approx(100_000.5 - 86_400)
    assert first.thin == (math.floor(100_000.5 - 86_400), 96_400.0)
    again = rule.plan(newest_t=100_060.5, thinned_until_t=first.thinned_until_t)
    assert again.thin == (96_400.0, 96_460.0)  # only what aged past the hour since
    assert rule.max_rows(40.0) == 144_000 + 82_800 + 2_400 + 2
    assert RetentionRule(retention_s=0).plan(1e9, -math.inf).delete_before_t is None
    assert rule.due(100.0, None) and not rule.due(100.0, 50.0) and rule.due(110.0, 50.0)


def check_log_stays_bounded(store: Store, seconds: float) -> None:
    """Log at RATE_HZ for `seconds` of data time, applying the rule as the gateway's log loop does."""
    t0 = 1.7e9
    last, thinned = None, -math.inf
    n = int(seconds * RATE_HZ)
    batch = int(RATE_HZ * 5)
    for start in range(0, n, batch):
        t = t0 + np.arange(start, min(n, start + batch)) / RATE_HZ
        store.log_positions([dict(seq=int(i), t=float(ti), x=1.0, y=2.0, u=0.0, v=0.0, calibrated=True, quality=1.0,
                                  n_links=14) for i, ti in zip(range(start, start + len(t)), t, strict=True)])
        newest = float(t[-1])
        if RULE.due(newest, last):
            last = newest
            plan = RULE.plan(newest, thinned)
            store.prune_positions(plan.delete_before_t)
            if plan.thin:
                store.thin_positions(*plan.thin, RULE.downsample_s)
            thinned = plan.thinned_until_t
        assert store.count_positions() <= RULE.max_rows(RATE_HZ)
    rows = store.positions(t0, t0 + seconds + 1, limit=10**6)
    ts = np.array([r.t for r in rows])
    newest = t0 + (n - 1) / RATE_HZ
    assert ts.min() >= newest - RULE.retention_s - RULE.prune_every_s - 1e-6  # nothing older than the retention
    recent = ts[ts >= newest - RULE.full_rate_s + 1e-6]
    assert len(recent) == pytest.approx(RULE.full_rate_s * RATE_HZ, abs=1)  # the last 100 s untouched
    old = ts[ts < newest - RULE.full_rate_s - RULE.prune_every_s - 1]
    assert len(old) > 100 and np.unique(np.floor(old)).size >= len(old) - 1  # one row per 1 s bucket


def test_the_log_stays_bounded_on_sqlite(tmp_path):
    store = Store(f"sqlite:///{tmp_path / 'gw.db'}")
    try:
        check_log_stays_bounded(store, seconds=800.0)
    finally:
        store.close()


@pytest.mark.postgres
def test_the_log_stays_bounded_on_postgres(postgres_url):
    store = Store(postgres_url)
    try:
        with store.session() as s, s.begin():
            from sqlalchemy import delete

            from pcc.gateway.service.store.tables import PositionRow

            s.execute(delete(PositionRow))
        check_log_stays_bounded(store, seconds=800.0)
    finally:
        store.close()
