"""The wire format of PROTOCOL.md: field layouts, one message dictionary, framing and CRCs.

What a node's firmware and the gateway must agree on byte for byte; no I/O, no emulation.
"""
