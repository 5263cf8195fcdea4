"""The serial protocol between gateway and nodes (PROTOCOL.md): `wire` (the format) and
`emulator` (nodes that speak it without hardware)."""
