"""Emulated DW1000 nodes that speak the wire format over TCP, a pty or in-process (`pcc emulate`).

They stand in for node firmware: `node` is the protocol state machine, `world` the simulated
reports, `faults` the injected faults, `mesh` the transports.
"""
