"""`pcc emulate`: emulated DW1000 nodes on TCP ports (docs/contract.md), until SIGINT or SIGTERM."""

from __future__ import annotations

import signal
import sys
import time

import click


@click.command(name="emulate")
@click.option("--scenario", default="office", show_default=True, help="simulator scenario")
@click.option("--person", default="P1", show_default=True, help="who walks: P0, P1, P2, or none (an empty room)")
@click.option("--seed", default=0, type=int, show_default=True)
@click.option("--host", default="127.0.0.1", show_default=True)
@click.option("--port-base", default=7000, type=click.IntRange(0, 65535), show_default=True,
              help="node i listens on port-base + i (0: any free ports)")
@click.option("--truth-out", type=click.Path(dir_okay=False, writable=True), default=None,
              help="CSV t,x,y,people: the true position of each superframe, t in Unix seconds at SYNC, and how "
                   "many people are in the room")
@click.option("--fault", "faults", multiple=True, metavar="NAME=VALUE",
              help="fault setting for all nodes, or nodeN.NAME=VALUE for one (repeatable), e.g. "
                   "drop_rate=0.05, corrupt_rate=1e-4, delay_ms=20, duplicate_rate=0.01, "
                   "reorder_rate=0.01, garbage_rate=0.01, disconnect_after_s=10, stall_after_s=5")
@click.option("--pty", "use_pty", is_flag=True, help="serve each node on a pseudo-terminal instead of TCP")
@click.option("--seconds", type=float, default=None, help="stop after this long (default: until stopped)")
@click.option("--session", type=int, default=0, show_default=True, help="the simulated day (0: the reference room)")
@click.option("--others", type=int, default=0, show_default=True, help="more walkers, never in --truth-out")
@click.option("--absent-fraction", "absent_fraction", type=float, default=0.0, show_default=True,
              help="fraction of the time the person is out of the room (--truth-out: empty x,y then)")
@click.option("--others-absent-fraction", "others_absent_fraction", type=float, default=0.0, show_default=True,
              help="the same for each of the other walkers (each on its own schedule)")
@click.option("--recording", "recording", type=click.Path(exists=True, dir_okay=False), default=None,
              help="play a register export (python -m pcc.firmware_protocol.emulator.recording export) "
                   "instead of simulating: superframe k is its frame k mod n, as node-host plays it")
def emulate(scenario: str, person: str, seed: int, host: str, port_base: int, truth_out: str | None,
            faults: tuple[str, ...], use_pty: bool, seconds: float | None, session: int, others: int,
            absent_fraction: float, others_absent_fraction: float, recording: str | None) -> None:
    """Emulated DW1000 nodes speaking firmware_protocol/PROTOCOL.md around a simulated walk."""
    from pcc.firmware_protocol.emulator.faults import parse_fault_specs
    from pcc.firmware_protocol.emulator.mesh import EmulatedMesh

    parse_fault_specs(list(faults), 255)  # fail fast, before the simulator is built
    if port_base and port_base + 5 > 65535:
        raise click.BadParameter(f"{port_base} + node ids exceed 65535", param_hint="--port-base")
    if recording is not None:
        from pcc.firmware_protocol.emulator.recording import RecordingExport, RecordingWorld

        try:
            world = RecordingWorld(RecordingExport(recording), truth_out=truth_out)
        except ValueError as exc:
            raise click.BadParameter(str(exc), param_hint="--recording") from None
        mesh = EmulatedMesh(faults=list(faults), world=world, seed=seed)
    else:
        mesh = EmulatedMesh(scenario, person, seed, list(faults), truth_out=truth_out, session=session, others=others,
                            absent_fraction=absent_fraction, others_absent_fraction=others_absent_fraction)
    # The handler only records the signal; the main thread looks every 0.1 s. Setting a
    # threading.Event from a handler can deadlock: the handler runs in the main thread, which may
    # hold the Event's own lock at that moment (inside `Event.wait`), as a Ctrl-C right after start
    # once did (the emulator never exited).
    signals: list[int] = []

    def on_signal(signum, frame) -> None:  # noqa: ARG001
        signals.append(signum)

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        targets = mesh.start_pty() if use_pty else mesh.start_tcp(host, port_base)
        for i, target in enumerate(targets):
            click.echo(f"node {i}: {target}")
        click.echo("emulating; stop with Ctrl-C or SIGTERM", err=True)
        sys.stdout.flush()
        deadline = None if seconds is None else time.monotonic() + seconds
        while not signals and (deadline is None or time.monotonic() < deadline):
            time.sleep(0.1 if deadline is None else max(0.0, min(0.1, deadline - time.monotonic())))
    finally:
        mesh.stop()
        for s, h in old.items():
            signal.signal(s, h)
    n = len(mesh.world.truth)
    click.echo(f"stopped after {sum(nd.counters.report_count for nd in mesh.nodes)} reports, "
               f"{n} superframes", err=True)
