"""What the gateway's diagnostics topic says: the few figures a Home Assistant user checks, from `/health`.

`<prefix>/<id>/diagnostics` is one retained JSON object, made from the `GatewayHealth` snapshot
the health loop puts on the bus: links up, superframe rate, node losses, inference latency, a
"mesh degraded" verdict, the environment-change score, the presence detector's empty room (and why
it was given up), and the last empty-room capture (done, refused and why). The publisher sends it
every `diagnostics_interval_s`, and at once when one of its states (not its figures) changes, so a
pressed capture button's outcome shows within a health interval. Pure: health in, JSON out.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

#: a link is up while its last fresh report is at most this many superframes old (a second)
LINK_UP_AGE_FRAMES = 40
#: the mesh is degraded below this share of the target superframe rate (30 of 40: a loaded host dips to
#: 35 for a second or two without losing anything), or with a link down
DEGRADED_RATE_SHARE = 0.75


@dataclass(frozen=True)
class Diagnostics:
    t: float
    links_up: int
    links: int
    nodes_connected: int
    nodes: int
    superframe_rate_hz: float | None
    node_losses: int  # times a node session was declared lost since start
    inference_ms: float | None  # median preprocessing + ONNX per chart, the last 2000
    mesh_degraded: bool
    mesh_problem: str | None
    environment_change: float | None
    environment_warning: bool
    presence: str  # the empty room: known, learning, capturing
    presence_problem: str | None  # why the last one was given up, while it is learnt again
    capture: str | None  # the last capture: capturing, done, refused
    capture_reason: str | None

    def states(self) -> tuple:
        """What changes rarely and must show at once (a change is published without waiting)."""
        return (self.mesh_degraded, self.environment_warning, self.presence, self.presence_problem,
                self.capture, self.capture_reason, self.links_up, self.nodes_connected)

    def to_dict(self) -> dict:
        return asdict(self)


def diagnostics_of(health) -> Diagnostics:
    """From a `pcc.gateway.service.health.GatewayHealth`."""
    links = health.links
    up = sum(1 for link in links if link.age_frames <= LINK_UP_AGE_FRAMES)
    sf = health.superframe
    rate = None if sf is None else round(sf.rate_hz, 2)
    problems = []
    if links and up < len(links):
        problems.append(f"{len(links) - up} of {len(links)} links down")
    if sf is not None and health.running and sf.rate_hz < DEGRADED_RATE_SHARE * sf.target_rate_hz:
        problems.append(f"{sf.rate_hz:.1f} superframes/s of {sf.target_rate_hz:g}")
    occupancy, env = health.occupancy, health.environment_change
    capture = occupancy.capture
    return Diagnostics(
        t=round(health.t, 3), links_up=up, links=len(links),
        nodes_connected=sum(1 for n in health.nodes if n.connected), nodes=len(health.nodes),
        superframe_rate_hz=rate, node_losses=sum(n.lost_events for n in health.nodes),
        inference_ms=health.inference.compute_ms_p50,
        mesh_degraded=bool(problems), mesh_problem="; ".join(problems) or None,
        environment_change=env.score, environment_warning=bool(env.warning),
        presence=occupancy.background, presence_problem=occupancy.problem,
        capture=None if capture is None else capture.state, capture_reason=None if capture is None else capture.reason,
    )
