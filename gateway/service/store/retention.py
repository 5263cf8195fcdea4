"""The position log's retention rule: full rate for the last hour, one row a second for the day, then gone.

At 40 Hz a day is 3.5 million rows; nobody needs yesterday's positions 40 times a second, and
where a person was is personal data that should not pile up. So, counted back from the newest
logged position (the data's own clock: the same rule holds for a replay at 100x real time):

* rows newer than `full_rate_s` (1 h) stay as they are;
* older ones are thinned to the first row of each `downsample_s` (1 s) bucket;
* rows older than `retention_s` (1 day) are deleted.

The rule is applied every `prune_every_s` (60 s) of data time, so the log holds at most
`max_rows(rate_hz)` rows: 144,000 + 82,800 + 2,400 = 229,200 at 40 Hz with the defaults.
`downsample_s = 0` keeps every row until `retention_s`; `retention_s = 0` keeps everything.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class PrunePlan:
    delete_before_t: float | None  # delete rows with t < this
    thin: tuple[float, float] | None  # thin rows with lo <= t < hi to one per bucket
    thinned_until_t: float  # where the next plan's thinning starts


@dataclass(frozen=True)
class RetentionRule:
    full_rate_s: float = 3600.0
    downsample_s: float = 1.0
    retention_s: float = 86400.0
    prune_every_s: float = 60.0

    def due(self, newest_t: float, last_prune_t: float | None) -> bool:
        return self.retention_s > 0 and (last_prune_t is None or newest_t - last_prune_t >= self.prune_every_s)

    def plan(self, newest_t: float, thinned_until_t: float) -> PrunePlan:
        """What to delete and thin now, given the newest logged time and how far thinning got."""
        if self.retention_s <= 0:
            return PrunePlan(None, None, thinned_until_t)
        delete_before = newest_t - self.retention_s
        thin = None
        done = thinned_until_t
        if self.downsample_s > 0 and self.full_rate_s < self.retention_s:
            # whole buckets only: a bucket is thinned once, when all of it is older than full_rate_s
            hi = math.floor((newest_t - self.full_rate_s) / self.downsample_s) * self.downsample_s
            lo = max(thinned_until_t, math.floor(delete_before / self.downsample_s) * self.downsample_s)
            if hi > lo:
                thin = (lo, hi)
                done = hi
        return PrunePlan(delete_before, thin, done)

    def max_rows(self, rate_hz: float) -> int:
        """The most rows the log can hold at `rate_hz` under this rule (the soak checks it)."""
        if self.retention_s <= 0:
            return math.inf  # type: ignore[return-value]
        slack = self.prune_every_s * rate_hz
        if self.downsample_s <= 0 or self.full_rate_s >= self.retention_s:
            return int(math.ceil(self.retention_s * rate_hz + slack))
        thinned = (self.retention_s - self.full_rate_s) / self.downsample_s
        return int(math.ceil(self.full_rate_s * rate_hz + thinned + slack)) + 2
