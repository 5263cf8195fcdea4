"""Zones: polygons in room metres (`geometry`: checks and the enter/exit tracker, pure) and the
running gateway's zone set (`service`: stored, tracked, events out)."""
